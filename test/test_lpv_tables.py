"""The Markdown tables of LPV models in the reports (airbrake_ros.analysis.lpv_tables)."""

from pathlib import Path

import pytest

from airbrake_ros.analysis.lpv_tables import (
    coefficients_markdown,
    comparison_markdown,
    ratio_markdown,
)
from airbrake_ros.core.models.lpv import simplified
from airbrake_ros.system.lpv_file import load_lpv

PAPER_FILE = Path(__file__).resolve().parents[1] / "config" / "lpv_paper.yaml"


@pytest.fixture(scope="module")
def paper():
    return load_lpv(PAPER_FILE)


def test_ratio_table_names_the_papers_constant(paper):
    assert "-0.0078" in ratio_markdown(paper.ratio_table())


def test_comparison_and_coefficient_tables(paper):
    md = comparison_markdown(paper, simplified(paper))
    assert "1.0049" in md and "0.9560+0.0618j" in md
    table = coefficients_markdown(paper)
    assert "| 2 bar | 0.01497 | 0.01529 | -1.923 | 0.9226 |" in table
    assert "| 4 bar | 0.01474 | 0.01851 | -1.9 | 0.902 |" in table
