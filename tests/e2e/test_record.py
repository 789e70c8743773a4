"""maze record: a scripted player drives the real event loop headless (SDL's dummy video
driver, events posted to pygame's queue), and the database it records goes through maze
observe and maze practice; the mouse-to-tilt map, the key map and the refusals (no pygame, no
display, a database in --out) on their own."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
pygame = pytest.importorskip("pygame")

from cli.maze import main  # noqa: E402
from experiments.maze.data import check_database  # noqa: E402
from experiments.maze.record import (  # noqa: E402
    Phase,
    RecordConfig,
    Recorder,
    action_for,
    mouse_to_tilt,
    run_record,
    tilt_to_mouse,
)
from sim.maze.board import Board  # noqa: E402
from sim.maze.physics import G_CM_S2, ROLLING  # noqa: E402
from sim.maze.render import MARBLE, BoardView  # noqa: E402

BOARD = "configs/mazes/labyrinth.yaml"
# A small window: the drawing is the same at any scale, and cheaper to run frame by frame.
CFG = RecordConfig(board=BOARD, window={"px_per_cm": 8.0})


def steer(rec: Recorder, pace: float, aim: np.ndarray | None = None) -> np.ndarray:
    """A simple player: the tilt that turns the marble's velocity toward *pace* cm/s at a
    point a few cm along the path line ahead of it (or at *aim*)."""
    s, path = rec.state, rec.games.path
    if aim is None:
        near = int(np.argmin(np.linalg.norm(path - s[:2], axis=1)))
        aim = path[min(near + 6, len(path) - 1)]
    d = aim - s[:2]
    want = pace * d / max(float(np.linalg.norm(d)), 1e-9)
    acc = 4.0 * (want - s[2:4])
    return np.arcsin(np.clip(acc / (ROLLING * G_CM_S2), -np.sin(0.08), np.sin(0.08)))


def key(name: str) -> pygame.event.Event:
    return pygame.event.Event(pygame.KEYDOWN, key=pygame.key.key_code(name))


class ScriptedPlayer:
    """Plays the games of *plan* through pygame's event queue: each is (how, then), how
    ``path`` (steer along the path), ``hole`` (roll into the hole nearest the start first)
    or ``quit_early`` (ESC after a second); then the key pressed when the game is over."""

    def __init__(self, plan: list[tuple[str, str]], view: BoardView, cfg: RecordConfig):
        self.plan, self.view, self.cfg = list(plan), view, cfg
        self.frames = 0
        self.pixel_checks: list[bool] = []

    def mouse(self, tilt: np.ndarray) -> None:
        pos = tilt_to_mouse(tilt, self.view, self.cfg.mouse.full_tilt_cm,
                            self.cfg.physics.max_tilt_rad)
        pygame.event.post(pygame.event.Event(pygame.MOUSEMOTION, pos=pos, rel=(0, 0),
                                             buttons=(0, 0, 0)))

    def __call__(self, rec: Recorder) -> None:
        self.frames += 1
        if self.frames % 200 == 0:  # the last frame drawn shows the marble where it is
            # off the highlight, which is up and left of the centre
            px = self.view.to_px(rec.state[:2]).round().astype(int) + 2
            colour = pygame.display.get_surface().get_at(tuple(px))[:3]
            self.pixel_checks.append(tuple(colour) == MARBLE)
        if rec.phase is Phase.READY:
            if not self.plan:
                pygame.event.post(key("q"))
                return
            self.mouse(np.zeros(2))  # level first, as the player is told
            pygame.event.post(key("space") if len(self.plan) % 2 else
                              pygame.event.Event(pygame.MOUSEBUTTONDOWN, button=1,
                                                 pos=(0, 0)))
            self.t_start = rec.game_time_s
        elif rec.phase is Phase.PLAYING:
            how = self.plan[0][0]
            if how == "quit_early" and rec.game_time_s > 1.0:
                pygame.event.post(key("escape"))
                self.plan.pop(0)
                return
            aim = None
            if how == "hole" and rec.falls == 0:
                holes = rec.board.holes
                aim = holes[np.argmin(np.linalg.norm(holes - rec.board.start, axis=1))]
            self.mouse(steer(rec, 4.0, aim))
        else:
            pygame.event.post(key(self.plan.pop(0)[1]))


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, ScriptedPlayer]:
    """Five games played: kept, abandoned, kept with a fall, discarded, kept."""
    mp = pytest.MonkeyPatch()
    mp.setenv("SDL_VIDEODRIVER", "dummy")
    out = tmp_path_factory.mktemp("record") / "db"
    board = Board.load(BOARD)
    from experiments.maze.record import HUD_PX

    view = BoardView.of(board, CFG.window.px_per_cm, top_px=HUD_PX)
    player = ScriptedPlayer([("path", "k"), ("quit_early", ""), ("hole", "return"),
                             ("path", "d"), ("path", "k")], view, CFG)
    try:
        line = run_record(CFG, out, config_file=Path("test"), realtime=False, on_frame=player)
    finally:
        mp.undo()
    assert "kept 3 of 5 games played" in line, line
    return out, player


def test_recorded_database_is_maze_demos_format(recorded: tuple[Path, ScriptedPlayer]
                                                 ) -> None:
    out, player = recorded
    games, summary = check_database(out)  # columns, rows, sha256 as maze demos writes them
    assert json.loads((out / "games.meta.json").read_text())["board"] == BOARD
    assert list(summary.game) == [0, 1, 2] and list(summary.attempts) == [1, 2, 2]
    assert summary.falls.tolist()[0] == 0 and summary.falls.tolist()[1] >= 1
    dt = 1 / CFG.physics.control_hz
    for g, df in games.groupby("game"):
        row = summary[summary.game == g].iloc[0]
        # game time = one control step per row + the penalty per fall (no stalls here)
        assert row.time_s == pytest.approx(len(df) * dt + CFG.rules.penalty_s * row.falls)
        assert np.allclose(np.diff(df.t_s), dt)
        assert (df[["dbx_rad_s", "dby_rad_s"]].abs() <= CFG.physics.max_tilt_rate_rad_s
                + 1e-9).all().all()
        # the board's next tilt is this tilt plus the applied rate over a step, except where
        # a fall put the marble down ahead (at rest, the board level)
        tilt = df[["bx_rad", "by_rad"]].to_numpy()
        rate = df[["dbx_rad_s", "dby_rad_s"]].to_numpy()
        moved = np.linalg.norm(np.diff(df[["x_cm", "y_cm"]].to_numpy(), axis=0), axis=1) > 1
        assert moved.sum() == row.falls
        assert np.allclose(tilt[1:][~moved], (tilt[:-1] + rate[:-1] * dt)[~moved], atol=1e-9)
    board = Board.load(BOARD)
    last = games.groupby("game").tail(1)[["x_cm", "y_cm"]].to_numpy()
    assert (np.linalg.norm(last - board.goal_center, axis=1) < board.spec.goal.radius + 1).all()
    attempts = pd.read_csv(out / "attempts.csv")
    assert attempts.accepted.tolist() == [1, 0, 1, 0, 1]
    assert attempts.finished.tolist() == [1, 0, 1, 1, 1]
    assert (out / "report.md").exists() and (out / "games.png").exists()
    assert player.pixel_checks and all(player.pixel_checks)


def test_recorded_database_goes_through_observe_and_practice(
        recorded: tuple[Path, ScriptedPlayer], tmp_path: Path) -> None:
    out, _ = recorded
    # Through, not how well: two observed games, one short test game (a game's cap is no
    # part of the database's provenance).
    common = ["--scale", "smoke", "--workers", "1", "--set", f"demos_dir={out}",
              "--set", "rules.max_game_s=5", "--set", "n_observed=[2]",
              "--set", "n_test_games=1",
              # A person's database has no simulated teacher to label (DAgger) or replay with
              # noise (DART): the servo variant is the one that learns from it alone.
              "--set", "variants=[servo]"]
    res = CliRunner().invoke(main, ["observe", "--out", str(tmp_path / "observe"), *common,
                                    "--set", "fig5.n_trials=0", "--set", "tracking.n_trials=0",
                                    "--set", "fit_rows=0"], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    fig7 = pd.read_csv(tmp_path / "observe" / "fig7_observe.csv")
    assert len(fig7) and (fig7.time_s > 0).all()
    res = CliRunner().invoke(main, ["practice", "--out", str(tmp_path / "practice"), *common,
                                    "--set", "curves.n_trials=0"], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    fig7 = pd.read_csv(tmp_path / "practice" / "fig7.csv")
    assert set(fig7.method) == {"observe", "practice_table", "practice_lwpr"}


def test_append_adds_games_and_refuses_without_it(recorded: tuple[Path, ScriptedPlayer],
                                                  tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    import shutil

    out = tmp_path / "db"
    shutil.copytree(recorded[0], out)
    before = (out / "games.csv").read_bytes()
    res = CliRunner().invoke(main, ["record", "--out", str(out)])
    assert res.exit_code == 2 and "--append" in res.output
    res = CliRunner().invoke(main, ["record", "--out", str(out), "--append",
                                    "--set", "board=configs/mazes/easy.yaml"])
    assert res.exit_code == 2 and "games.meta.json: board:" in res.output, res.output
    assert (out / "games.csv").read_bytes() == before
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    view = BoardView.of(Board.load(BOARD), CFG.window.px_per_cm, top_px=58)
    line = run_record(CFG, out, config_file=Path("test"), append=True, realtime=False,
                      on_frame=ScriptedPlayer([("quit_early", ""), ("path", "k")], view, CFG))
    assert "4 games in the database" in line, line
    games, summary = check_database(out)
    assert list(summary.game) == [0, 1, 2, 3] and list(summary.attempts) == [1, 2, 2, 2]
    assert (out / "games.csv").read_bytes().startswith(before)
    assert len(pd.read_csv(out / "attempts.csv")) == 7


def test_mouse_sets_the_tilt_the_marble_rolls_toward() -> None:
    board = Board.load(BOARD)
    view = BoardView.of(board, 30.0, top_px=58)
    full, max_tilt = 10.0, 0.14
    centre = tuple(view.to_px(view.centre_cm))
    assert np.allclose(mouse_to_tilt(centre, view, full, max_tilt), 0)
    right_up = view.to_px(view.centre_cm + [5.0, 2.5])  # half and a quarter of full_tilt_cm
    assert np.allclose(mouse_to_tilt(right_up, view, full, max_tilt), [0.07, 0.035])
    far = view.to_px(view.centre_cm + [-40.0, -40.0])
    assert np.allclose(mouse_to_tilt(far, view, full, max_tilt), [-max_tilt, -max_tilt])
    for tilt in ([0.01, -0.05], [0.14, 0.0], [-0.002, 0.09]):
        back = mouse_to_tilt(tilt_to_mouse(np.array(tilt), view, full, max_tilt), view, full,
                             max_tilt)
        assert np.allclose(back, tilt, atol=max_tilt / full / view.px_per_cm)  # a pixel
    # The board turns toward the asked tilt at the physics' rate limit, and the marble rolls
    # toward the mouse.
    rec = Recorder(board, CFG.physics, CFG.rules)
    rec.start()
    rec.step(np.array([0.1, 0.0]))
    assert rec.state[4] == pytest.approx(CFG.physics.max_tilt_rate_rad_s / 60)
    for _ in range(20):
        rec.step(np.array([0.1, 0.0]))
    assert rec.state[4] == pytest.approx(0.1) and rec.state[2] > 0


def test_keys() -> None:
    assert action_for(Phase.READY, key="space") == "start"
    assert action_for(Phase.READY, click=True) == "start"
    assert action_for(Phase.PLAYING, click=True) is None
    assert action_for(Phase.PLAYING, key="q") is None  # no quitting by a stray key mid-game
    assert action_for(Phase.PLAYING, key="escape") == "abandon"
    assert action_for(Phase.REVIEW, key="return") == "keep"
    assert action_for(Phase.REVIEW, key="backspace") == "discard"
    assert action_for(Phase.REVIEW, key="space") is None


def test_unfinished_game_cannot_be_kept() -> None:
    rules = CFG.rules.model_copy(update={"max_game_s": 0.5})
    rec = Recorder(Board.load(BOARD), CFG.physics, rules)
    rec.start()
    while not rec.step(np.zeros(2)):
        pass
    assert rec.phase is Phase.REVIEW and not rec.keep() and not rec.kept
    rec.discard()
    assert rec.attempts[0]["finished"] == 0 and rec.attempts[0]["accepted"] == 0


def test_no_display_or_no_pygame_one_line_exit_2(tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "db"
    for var in ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER"):
        monkeypatch.delenv(var, raising=False)
    if sys.platform.startswith("linux"):
        res = CliRunner().invoke(main, ["record", "--out", str(out)])
        assert res.exit_code == 2, res.output
        assert res.output.count("\n") == 1 and "needs a display" in res.output
    monkeypatch.setitem(sys.modules, "pygame", None)  # import pygame raises ImportError
    res = CliRunner().invoke(main, ["record", "--out", str(out)])
    assert res.exit_code == 2, res.output
    assert res.output.count("\n") == 1 and "pip install -e '.[record]'" in res.output
    assert not out.exists()
    res = CliRunner().invoke(main, ["record", "--set", "mouse.full_tilt_cm=0"])
    assert res.exit_code == 2 and "mouse.full_tilt_cm" in res.output
    res = CliRunner().invoke(main, ["record", "--out", "configs/mazes"])
    assert res.exit_code == 2 and "inside configs/" in res.output
