"""The README's headline table is what `colson report` writes from the committed results."""

from pathlib import Path

from colson.eval.headline import BEGIN, END, SOURCES, headline_markdown
from colson.eval.report import load_results

ROOT = Path(__file__).resolve().parents[2]


def _results():
    return [r for d in SOURCES for r in load_results(ROOT / d)]


def test_the_readme_table_is_the_generated_one():
    readme = (ROOT / "README.md").read_text()
    assert BEGIN in readme and END in readme, "README.md lost the headline table's markers"
    block = readme[readme.index(BEGIN):readme.index(END) + len(END)]
    generated = headline_markdown(_results())
    assert generated, "the committed results lack a row of the headline table"
    assert block == generated, "README.md's headline table differs from the one `colson report` writes"
    assert (ROOT / "experiments/report/headline.md").read_text() == generated + "\n"


def test_a_missing_row_gives_no_table():
    results = [r for r in _results() if r.config.scenario != "companion"]
    assert headline_markdown(results) == ""
