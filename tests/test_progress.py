"""Progress reports: plain newline-terminated lines off a terminal, a tqdm bar on one, silence
when disabled, items passed through unchanged."""
import io

import pytest

from ectlab.run.progress import ENV_VAR, INTERVAL_VAR, Progress, enabled, plain_interval, progress


class FakeTTY(io.StringIO):
    def isatty(self):
        return True


@pytest.fixture(autouse=True)
def _clean_env(monkeypatch):
    monkeypatch.delenv(ENV_VAR, raising=False)
    monkeypatch.delenv(INTERVAL_VAR, raising=False)


def test_plain_lines_off_a_terminal():
    out = io.StringIO()
    items = [("a", 1), ("b", 2), ("c", 3)]
    got = list(progress(iter(items), "demos goal/goal_01", total=3, file=out, mininterval=0, unit="demo"))
    assert got == items
    text = out.getvalue()
    assert "\r" not in text and text.endswith("\n")
    lines = text.splitlines()
    assert len(lines) == 4                                       # start, then one per item
    assert all(line.startswith("demos goal/goal_01:") for line in lines)
    assert "0/3" in lines[0] and "3/3" in lines[-1] and "100%" in lines[-1]


def test_plain_lines_are_rate_limited():
    out = io.StringIO()
    assert list(progress(range(500), "train run", file=out, mininterval=3600)) == list(range(500))
    lines = out.getvalue().splitlines()
    assert len(lines) == 2 and "0/500" in lines[0] and "500/500" in lines[1]   # start and end only


def test_counter_initial_postfix_and_callback_style():
    out = io.StringIO()
    with Progress("train x", total=10, initial=4, unit="step", file=out, mininterval=0) as bar:
        for _ in bar.wrap(range(4, 10)):
            bar.set_postfix("loss=0.5")
    lines = out.getvalue().splitlines()
    assert "4/10" in lines[0] and "10/10" in lines[-1] and "loss=0.5" in lines[-1]
    out = io.StringIO()
    bar = Progress("evaluate m", total=5, file=out, mininterval=0)
    for done in (2, 5):                                          # evaluate's progress(done, total) callback
        bar.update_to(done)
    bar.close()
    bar.close()                                                  # closing twice writes nothing more
    assert [line.split("|")[-1].split()[0] for line in out.getvalue().splitlines()] == ["0/5", "2/5", "5/5"]


def test_unknown_total_and_sys_stderr_default(capsys):
    assert list(progress((i for i in range(3)), "replays", mininterval=0)) == [0, 1, 2]
    err = capsys.readouterr().err                                # sys.stderr looked up when the report starts
    assert "replays: 3" in err and "\r" not in err and err.endswith("\n")


def test_disabled_writes_nothing(monkeypatch):
    for off in ("0", "false", "OFF", "no"):
        monkeypatch.setenv(ENV_VAR, off)
        assert not enabled()
        out, tty = io.StringIO(), FakeTTY()
        assert list(progress(range(7), "x", file=out, mininterval=0)) == list(range(7))
        with Progress("y", total=3, file=tty) as bar:
            bar.update(3)
        assert out.getvalue() == "" and tty.getvalue() == ""
    monkeypatch.setenv(ENV_VAR, "1")
    assert enabled()
    out = io.StringIO()
    list(progress(range(2), "z", file=out, enable=False))
    assert out.getvalue() == ""


def test_terminal_gets_a_tqdm_bar():
    tty = FakeTTY()
    assert list(progress(range(20), "bar", file=tty)) == list(range(20))
    assert "\r" in tty.getvalue() and "20/20" in tty.getvalue()   # redrawn in place


def test_interval_from_the_environment(monkeypatch):
    assert plain_interval() == 30.0
    monkeypatch.setenv(INTERVAL_VAR, "0")
    out = io.StringIO()
    list(progress(range(3), "x", file=out))
    assert len(out.getvalue().splitlines()) == 4
    monkeypatch.setenv(INTERVAL_VAR, "soon")
    with pytest.raises(ValueError, match="ECTLAB_PROGRESS_INTERVAL='soon'"):
        plain_interval()
    monkeypatch.setenv(INTERVAL_VAR, "-1")
    with pytest.raises(ValueError, match=">= 0"):
        plain_interval()
