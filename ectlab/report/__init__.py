"""Reporting: the one registry of every table and figure the workflow makes
(:mod:`ectlab.report.registry`)."""
from .registry import ARTIFACTS, Artifact, artifact, paper_figures, paper_tables

__all__ = ["ARTIFACTS", "Artifact", "artifact", "paper_figures", "paper_tables"]
