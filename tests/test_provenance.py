"""The lock record: constraints parsing, mismatch detection, environment hash."""
from pathlib import Path

import pytest

from ectlab.run.provenance import (constraints_mismatch, environment_sha256, installed_packages, provenance,
                               read_constraints, repo_constraints)


def test_read_constraints_normalises_names_and_rejects_non_pins(tmp_path):
    f = tmp_path / "c.txt"
    f.write_text("# header\nImageIO==2.38.2\ntorch==2.13.0+cpu  # local label kept\n\nscikit_learn==1.9.1\n")
    assert read_constraints(f) == {"imageio": "2.38.2", "torch": "2.13.0+cpu", "scikit-learn": "1.9.1"}
    f.write_text("numpy>=2\n")
    with pytest.raises(ValueError, match="c.txt"):
        read_constraints(f)


def test_mismatch_names_the_package_and_both_versions():
    assert constraints_mismatch({"a": "1", "b": "2"}, {"a": "1", "b": "3"}) == {"b": ("2", "3")}
    assert constraints_mismatch({"c": "1"}, {}) == {}          # a constraint does not force an install


def test_environment_hash_is_order_free_and_version_sensitive():
    assert environment_sha256({"a": "1", "b": "2"}) == environment_sha256({"b": "2", "a": "1"})
    assert environment_sha256({"a": "1", "b": "2"}) != environment_sha256({"a": "1", "b": "3"})
    pk = installed_packages()
    assert "torch" in pk and "ectlab" not in pk
    assert environment_sha256() == environment_sha256(pk)


def test_the_checkout_environment_meets_its_constraints():
    """The README's set-up installs constraints.txt exactly, so its pins are what runs."""
    c = repo_constraints()
    assert c is not None and c == Path(__file__).resolve().parents[1] / "constraints.txt"
    rec = provenance(c)
    assert rec["constraints_match"], rec["constraints_mismatch"]
    assert rec["environment_sha256"] == environment_sha256()
