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


def _folder(root: Path, name: str, claims: list[tuple[str, str, int]], scale: str) -> None:
    from experiments.claims import Claim, write_claims

    (root / name).mkdir(parents=True)
    (root / name / "report.md").write_text(f"# Report of {name}\n\n![f](f.png)\n")
    (root / name / "f.png").write_bytes(b"png")
    (root / name / "manifest.json").write_text(f'{{"scale": "{scale}", "seed": 0}}')
    write_claims(root / name, [Claim(c, "p", "o", v, n, "trials") for c, v, n in claims], scale)


def test_contents_claims_summary_and_papers_order(tmp_path: Path) -> None:
    _folder(tmp_path, "lagr-eval", [("collides more", "agrees", 40)], "paper")
    _folder(tmp_path, "maze-practice", [("human level", "disagrees", 1)], "smoke")
    _folder(tmp_path, "maze-observe", [], "smoke")
    text = gather(tmp_path)
    summary = text[text.index("## Claims at a glance"):text.index("## Report of")]
    # Every claim once, smoke verdicts marked with their sample, paper verdicts bare.
    assert "| `maze-practice` | human level | p | o | disagrees (smoke scale, n = 1 trials) |" \
        in summary
    assert "| `lagr-eval` | collides more | p | o | agrees |" in summary
    contents = text[text.index("## Contents"):text.index("## Claims at a glance")]
    assert contents.index("maze-observe") < contents.index("maze-practice") \
        < contents.index("lagr-eval")  # the papers' order, not the folders'
    assert "(#report-of-lagr-eval-lagr-eval)" in contents


def test_reference_copies_figures_and_fills_status_blocks(tmp_path: Path) -> None:
    from experiments.report import STATUS_BEGIN, STATUS_END, fill_status, write_reference

    results, root = tmp_path / "results", tmp_path / "repo"
    _folder(results, "maze-practice", [("human level", "disagrees", 3)], "quick")
    (root / "docs").mkdir(parents=True)
    (root / "README.md").write_text(f"intro\n{STATUS_BEGIN}\nold\n{STATUS_END}\nend\n")
    (root / "docs" / "plain.md").write_text("no block\n")
    reference = root / "results" / "reference"
    write_reference(results, reference, root)
    assert (reference / "maze-practice" / "f.png").read_bytes() == b"png"
    report = (reference / "REPORT.md").read_text()
    assert "_Reference report at quick scale, gathered by code" in report and "cores" in report
    assert fill_status(reference, root) == [root / "README.md"]
    readme = (root / "README.md").read_text()
    assert "old" not in readme and readme.startswith("intro\n") and readme.endswith("end\n")
    assert "disagrees (quick scale, n = 3 trials)" in readme
    assert "(results/reference/REPORT.md)" in readme
    assert fill_status(reference, root) == []  # idempotent


def test_status_block_keeps_the_papers_claims_and_counts_the_rest(tmp_path: Path) -> None:
    from experiments.report import status_block

    _folder(tmp_path, "maze-practice", [("human level", "disagrees", 5),
                                        ("beyond the paper, DAgger: human level", "agrees", 5)],
            "quick")
    _folder(tmp_path, "maze-practice-heldout-open", [("human level", "agrees", 3)], "quick")
    block = status_block(tmp_path, "REPORT.md")
    assert "| `maze-practice` | human level |" in block
    assert "DAgger" not in block and "heldout" not in block
    assert "2 more claims" in block
    full = gather(tmp_path)  # the report itself keeps every claim
    assert "DAgger" in full and "| `maze-practice-heldout-open` | human level |" in full


def test_bad_arguments_write_nothing(tmp_path, monkeypatch, capsys):
    import pytest

    from experiments.report import main

    monkeypatch.chdir(tmp_path)
    for argv, code in ((["--help"], 0), (["missing"], 2), (["--bogus"], 2)):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == code
    assert "missing: no such results folder" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())  # no folder named after an option, no REPORT.md
