"""--format: every figure as PNG and, on request, the other formats beside it."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pytest  # noqa: E402

from experiments import figures  # noqa: E402


def test_parse_formats_refuses_unknown_and_empty() -> None:
    assert figures.parse_formats(" PNG, svg,svg ") == ("png", "svg")
    for bad in ("tif", "png,jpeg", " , "):
        with pytest.raises(ValueError, match="figure format"):
            figures.parse_formats(bad)


def test_save_figure_writes_png_and_the_chosen_formats(tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    fig, ax = plt.subplots()
    ax.plot([0, 1], [1, 0])
    monkeypatch.setenv(figures.ENV, "svg,pdf")
    figures.save_figure(fig, tmp_path / "f.png")
    plt.close(fig)
    assert (tmp_path / "f.png").read_bytes()[:4] == b"\x89PNG"
    assert b"<svg" in (tmp_path / "f.svg").read_bytes()[:500]
    assert (tmp_path / "f.pdf").read_bytes()[:4] == b"%PDF"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.pdf", "f.png", "f.svg"]
