"""results/REPORT.md: each experiment's report under its own heading, named by its folder."""

from __future__ import annotations

from pathlib import Path

from experiments.report import gather


def test_gather_names_each_folder_in_its_heading(tmp_path: Path) -> None:
    for folder in ("maze-practice", "maze-practice-heldout-zigzag"):
        (tmp_path / folder).mkdir()
        (tmp_path / folder / "report.md").write_text(
            "# Fig 7 (`maze practice`)\n\ntext\n\n## Sub\n\n![fig7](fig7.png)\n")
    text = gather(tmp_path)
    assert "## Fig 7 (`maze practice`) (`maze-practice/`)" in text
    assert "## Fig 7 (`maze practice`) (`maze-practice-heldout-zigzag/`)" in text
    assert text.count("## Sub\n") == 2  # only the report's own heading is named
    assert "![fig7](maze-practice-heldout-zigzag/fig7.png)" in text
    assert text.index("(`maze-practice/`)") < text.index("(`maze-practice-heldout-zigzag/`)")
