"""``maze record``: a person plays the simulated board with the mouse, and the games they keep
become a teacher database (the same files ``maze demos`` writes, by the same writer).

The paper's human games were played on a simulated board "controlled with a mouse"; how the
mouse maps onto the board is not given. Ours: the mouse's position, measured from the board's
centre in board centimetres, asks for a tilt proportional to it on each axis (the full tilt at
``mouse.full_tilt_cm``), so the marble rolls toward the mouse; the board turns toward that tilt
as fast as the physics' tilt-rate limit allows, one physics step per frame at the control rate
(60 Hz). A fall or a stall moves the marble forward with the 10 s penalty (the game rules).

The parts a test can drive without a screen are apart from the event loop: the mouse-to-tilt
map (:func:`mouse_to_tilt`), the game and its record (:class:`Recorder`), the key map
(:func:`action_for`) and the drawing (:func:`draw_frame`, on any Surface). The loop
(:func:`run_loop`) reads only pygame's event queue, so a script that posts events there plays
through the very loop a person does.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from enum import Enum
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
from pydantic import Field

from experiments.config import ConfigError, StrictModel
from experiments.maze.data import (
    GAME_COLUMNS,
    META_FILE,
    SUMMARY_COLUMNS,
    check_database,
    check_provenance,
    load_board,
    write_database,
)
from experiments.paths import resolve_path
from sim.maze.board import Board
from sim.maze.game import MazeGames, RuleParams
from sim.maze.physics import PhysicsParams

if TYPE_CHECKING:
    import pygame

    from sim.maze.render import BoardView

Previous = tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame] | None  # games, summary, attempts
ATTEMPT_COLUMNS = ["game", "attempt", "time_s", "falls", "stalls", "finished", "accepted"]
INSTALL = "pip install -e '.[record]'"
HUD_PX = 58  # the text strip above the board


class RecordUnavailable(ConfigError):
    """No window can be opened (pygame missing, no display): one line, exit status 2."""


class MouseConfig(StrictModel):
    """How the mouse sets the board's tilt (the paper: "controlled with a mouse", no more)."""

    # The mouse this far (board cm) from the board's centre, on an axis, asks for the
    # physics' full tilt on that axis; nearer, proportionally less.
    full_tilt_cm: float = Field(10.0, gt=0)


class WindowConfig(StrictModel):
    px_per_cm: float = Field(30.0, ge=4)  # the board's scale on screen


class RecordConfig(StrictModel):
    """``maze record``: the board, its physics and rules, the mouse and the window."""

    board: str = "configs/mazes/labyrinth.yaml"
    physics: PhysicsParams = PhysicsParams()
    rules: RuleParams = RuleParams()
    mouse: MouseConfig = MouseConfig()
    window: WindowConfig = WindowConfig()


# --- the mouse ------------------------------------------------------------------------------
def mouse_to_tilt(mouse_px: tuple[float, float], view: BoardView, full_tilt_cm: float,
                  max_tilt_rad: float) -> np.ndarray:
    """The tilt (bx, by) the mouse at window pixel *mouse_px* asks for: its offset from the
    board's centre in board cm (y up) / *full_tilt_cm* x the full tilt, each axis clipped."""
    offset = view.to_cm(np.asarray(mouse_px, dtype=float)) - view.centre_cm
    return np.clip(offset / full_tilt_cm, -1.0, 1.0) * max_tilt_rad


def tilt_to_mouse(tilt: np.ndarray, view: BoardView, full_tilt_cm: float,
                  max_tilt_rad: float) -> tuple[int, int]:
    """Where the mouse asks for *tilt* (the inverse of :func:`mouse_to_tilt`, to a pixel)."""
    u = np.clip(np.asarray(tilt, dtype=float) / max_tilt_rad, -1.0, 1.0)
    x, y = view.to_px(view.centre_cm + u * full_tilt_cm)
    return int(round(float(x))), int(round(float(y)))


# --- the game and its record ----------------------------------------------------------------
class Phase(Enum):
    READY = "ready"  # waiting for the player to start a game
    PLAYING = "playing"
    REVIEW = "review"  # a game has ended: keep it or discard it


class Recorder:
    """The games of one session and what is kept of them; no window, no pygame.

    Each step the board is driven toward the tilt the mouse asks for at the rate that would
    reach it within the step, which the physics clips to its tilt-rate limit; the rows are
    those of ``maze demos`` (the state before the step, the rates the board turned at).
    Games kept are numbered on from *first_game*; ``attempts`` counts every game played for
    a database slot (kept or not), as ``maze demos`` counts its teacher's.
    """

    def __init__(self, board: Board, physics: PhysicsParams, rules: RuleParams, *,
                 first_game: int = 0):
        self.board = board
        self.games = MazeGames(board, 1, physics, rules)
        self.dt = self.games.dt
        self.phase = Phase.READY
        self.slot = first_game  # the number the next kept game gets
        self.tries = 0  # games played for this slot so far
        self.rows: list[np.ndarray] = []
        self.kept: list[pd.DataFrame] = []
        self.summary: list[dict[str, Any]] = []
        self.attempts: list[dict[str, Any]] = []
        self.last: dict[str, Any] | None = None  # the game under review
        self.last_fall_t: float | None = None  # when the marble last fell (game time, s)

    @property
    def state(self) -> np.ndarray:
        return self.games.state()[0]

    @property
    def game_time_s(self) -> float:
        return float(self.games.game_time_s[0])

    @property
    def falls(self) -> int:
        return int(self.games.falls[0])

    def start(self) -> None:
        """A new game: the marble at rest at the start, the board level."""
        self.games.reset()
        self.rows = []
        self.last_fall_t = None
        self.phase = Phase.PLAYING

    def step(self, target_tilt: np.ndarray) -> bool:
        """One control step toward *target_tilt*; True when the game has ended."""
        assert self.phase is Phase.PLAYING
        s = self.state
        rate = (np.asarray(target_tilt, dtype=float) - s[4:6]) / self.dt
        res = self.games.step(rate[None])
        # As maze demos' rows: the state at the step's start, its time, the applied rates.
        self.rows.append(np.concatenate([[self.games.t_s[0] - self.dt], s,
                                         res.applied_rates[0], [float(res.contact[0])]]))
        if res.fell[0] or res.stalled[0]:
            self.last_fall_t = self.game_time_s
        if res.done[0]:
            self._ended(finished=bool(self.board.in_goal(self.games.physics.pos)[0]))
            return True
        return False

    def _ended(self, finished: bool) -> None:
        self.tries += 1
        self.last = {"time_s": self.game_time_s, "falls": self.falls,
                     "stalls": int(self.games.stalls[0]), "finished": finished}
        self.phase = Phase.REVIEW

    def abandon(self) -> None:
        """The player gives up the game in play: logged as a discarded attempt."""
        if self.phase is Phase.PLAYING:
            self._ended(finished=False)
        if self.phase is Phase.REVIEW:
            self.discard()

    def keep(self) -> bool:
        """Keep the game under review in the database (a finished game only)."""
        if self.phase is not Phase.REVIEW or not self.last or not self.last["finished"]:
            return False
        steps = pd.DataFrame(np.asarray(self.rows), columns=GAME_COLUMNS[1:])
        steps.insert(0, "game", self.slot)
        steps["contact"] = steps["contact"].astype(int)
        self.kept.append(steps)
        self.summary.append({"game": self.slot, "time_s": self.last["time_s"],
                             "falls": self.last["falls"], "attempts": self.tries})
        self._log(accepted=True)
        self.slot += 1
        self.tries = 0
        self.phase = Phase.READY
        return True

    def discard(self) -> None:
        if self.phase is Phase.REVIEW:
            self._log(accepted=False)
            self.phase = Phase.READY

    def _log(self, accepted: bool) -> None:
        assert self.last is not None
        self.attempts.append({"game": self.slot, "attempt": self.tries - 1,
                              "time_s": self.last["time_s"], "falls": self.last["falls"],
                              "stalls": self.last["stalls"],
                              "finished": int(self.last["finished"]),
                              "accepted": int(accepted)})
        self.last = None


# --- keys -----------------------------------------------------------------------------------
KEYS: dict[str, tuple[str, ...]] = {  # pygame.key.name of the keys for each action
    "start": ("space",), "keep": ("k", "return"), "discard": ("d", "backspace"),
    "abandon": ("escape",), "quit": ("q",),
}
PHASE_ACTIONS = {Phase.READY: ("start", "quit"), Phase.PLAYING: ("abandon",),
                 Phase.REVIEW: ("keep", "discard", "quit")}


def action_for(phase: Phase, key: str | None = None, click: bool = False) -> str | None:
    """What a key (by its pygame name) or a left click does in *phase*, or None."""
    if click:
        return "start" if phase is Phase.READY else None
    for action in PHASE_ACTIONS[phase]:
        if key in KEYS[action]:
            return action
    return None


# --- drawing --------------------------------------------------------------------------------
def hud_lines(rec: Recorder) -> tuple[str, str]:
    """The two lines of text above the board: where the session stands, and the keys."""
    kept = f"kept {len(rec.kept)} of {len(rec.attempts)} played"
    if rec.phase is Phase.READY:
        return (f"Game {rec.slot} ready · {kept}",
                "Mouse on the cross = level. SPACE or click: start · Q: quit and save")
    if rec.phase is Phase.PLAYING:
        fell = (rec.last_fall_t is not None and rec.game_time_s - rec.last_fall_t < 1.5)
        return (f"Game {rec.slot} · {rec.game_time_s:5.1f} s · falls {rec.falls}"
                + ("   moved forward: +10 s" if fell else ""),
                "The mouse tilts the board toward it · ESC: abandon the game")
    last = rec.last or {}
    if last.get("finished"):
        return (f"Game {rec.slot} finished: {last['time_s']:.1f} s, {last['falls']} falls",
                "K or Enter: keep it · D or Backspace: discard it · Q: discard and quit")
    return (f"Game {rec.slot}: time cap reached, not finished",
            "D or Backspace: discard it · Q: discard and quit")


def draw_frame(surface: pygame.Surface, rec: Recorder, view: BoardView, cfg: RecordConfig,
               target: np.ndarray, background: pygame.Surface,
               font: pygame.font.Font) -> None:
    """One frame: the board, the tilt gauge, the marble and the text strip."""
    from sim.maze.render import draw_scene

    draw_scene(surface, rec.board, view, rec.state, target=target,
               max_tilt_rad=cfg.physics.max_tilt_rad, gauge_cm=cfg.mouse.full_tilt_cm,
               background=background)
    for k, line in enumerate(hud_lines(rec)):
        surface.blit(font.render(line, True, (235, 235, 235)), (12, 8 + 24 * k))


def background_for(rec: Recorder, view: BoardView) -> pygame.Surface:
    """The board drawn once (walls, holes, goal, path), blitted under every frame."""
    import pygame

    from sim.maze.render import draw_board

    surface = pygame.Surface(view.window_px)
    draw_board(surface, rec.board, view, rec.games.path)
    return surface


# --- the window -----------------------------------------------------------------------------
def import_pygame() -> Any:
    """pygame, or :class:`RecordUnavailable` naming the extra to install."""
    from gymnasium.error import DependencyNotInstalled

    from sim.viewer import require_pygame

    try:
        return require_pygame()
    except DependencyNotInstalled:
        raise RecordUnavailable(f"maze record needs pygame, which is not installed: "
                                f"{INSTALL}") from None


def open_window(size: tuple[int, int], title: str) -> pygame.Surface:
    """The game's window, or :class:`RecordUnavailable` if there is no screen to put it on."""
    pygame = import_pygame()
    forced = os.environ.get("SDL_VIDEODRIVER")  # e.g. dummy: a window without a screen
    if (sys.platform.startswith(("linux", "freebsd")) and not forced
            and not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY")):
        raise RecordUnavailable("maze record needs a display to open its window (neither "
                                "DISPLAY nor WAYLAND_DISPLAY is set)")
    try:
        pygame.display.init()
        pygame.font.init()
        screen = pygame.display.set_mode(size)
    except pygame.error as exc:
        pygame.display.quit()
        raise RecordUnavailable(f"maze record cannot open a window: {exc}") from None
    pygame.display.set_caption(title)
    return screen


def run_loop(screen: pygame.Surface, rec: Recorder, view: BoardView, cfg: RecordConfig, *,
             on_keep: Callable[[Recorder], None], realtime: bool = True,
             on_frame: Callable[[Recorder], None] | None = None) -> None:
    """Until the player quits: read the events, step the game in play, draw, wait for the
    next 1/control_hz (with *realtime*). *on_frame* runs before each frame's events (a
    scripted player posts its events there)."""
    import pygame

    clock = pygame.time.Clock()
    background = background_for(rec, view)
    font = pygame.font.Font(None, 26)
    mouse: tuple[int, int] = pygame.mouse.get_pos()
    hz, max_tilt = cfg.physics.control_hz, cfg.physics.max_tilt_rad
    while True:
        if on_frame is not None:
            on_frame(rec)
        for event in pygame.event.get():
            if event.type == pygame.QUIT:
                rec.abandon()
                return
            if event.type == pygame.MOUSEMOTION:
                mouse = event.pos
                continue
            if event.type == pygame.KEYDOWN:
                action = action_for(rec.phase, key=pygame.key.name(event.key))
            elif event.type == pygame.MOUSEBUTTONDOWN and event.button == 1:
                action = action_for(rec.phase, click=True)
            else:
                continue
            if action == "start":
                rec.start()
            elif action == "keep" and rec.keep():
                on_keep(rec)
            elif action == "discard":
                rec.discard()
            elif action == "abandon":
                rec.abandon()
            elif action == "quit":
                rec.abandon()
                return
        target = mouse_to_tilt(mouse, view, cfg.mouse.full_tilt_cm, max_tilt)
        if rec.phase is Phase.PLAYING:
            rec.step(target)
        draw_frame(screen, rec, view, cfg, target, background, font)
        pygame.display.flip()
        if realtime:
            clock.tick(hz)


# --- the database ---------------------------------------------------------------------------
def _previous(out: Path, append: bool, cfg: RecordConfig, config_file: Path) -> Previous:
    """The database already in *out* to add to (``--append``), checked; None for a new one."""
    present = [n for n in (META_FILE, "games.csv", "games_summary.csv") if (out / n).exists()]
    if not append:
        if present:
            raise ConfigError(f"--out {out}: holds a teacher database ({present[0]}); "
                              f"--append adds games to it, or choose another --out")
        return None
    if not present:
        return None
    games, summary = check_database(out)
    check_provenance(out, cfg, config_file, None)  # the same board, physics and rules
    attempts = pd.DataFrame(columns=ATTEMPT_COLUMNS)
    if (out / "attempts.csv").exists():
        try:
            attempts = pd.read_csv(out / "attempts.csv")
        except (ValueError, pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
            raise ConfigError(f"{out / 'attempts.csv'}: not a CSV table "
                              f"({' '.join(str(exc).split())[:120]})") from None
        missing = [c for c in ATTEMPT_COLUMNS if c not in attempts.columns]
        if missing:
            raise ConfigError(f"{out / 'attempts.csv'}: missing column {', '.join(missing)}")
    return games, summary, attempts[ATTEMPT_COLUMNS]


def _cat(frames: list[pd.DataFrame], columns: list[str]) -> pd.DataFrame:
    frames = [f for f in frames if len(f)]
    return pd.concat(frames, ignore_index=True)[columns] if frames else \
        pd.DataFrame(columns=columns)


def tables(rec: Recorder, previous: Previous) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    """games, summary and attempts: what was there before, then this session's."""
    before = list(previous) if previous is not None else [pd.DataFrame()] * 3
    return (_cat([before[0], *rec.kept], GAME_COLUMNS),
            _cat([before[1], pd.DataFrame(rec.summary, columns=SUMMARY_COLUMNS)],
                 SUMMARY_COLUMNS),
            _cat([before[2], pd.DataFrame(rec.attempts, columns=ATTEMPT_COLUMNS)],
                 ATTEMPT_COLUMNS))


def save(out: Path, rec: Recorder, previous: Previous,
         board: str) -> None:
    """The database with every game kept so far, by ``maze demos``' writer, and the log of
    every game played (written after each kept game, so a crash loses none of them)."""
    from experiments.engine import write_csv_atomic

    games, summary, attempts = tables(rec, previous)
    write_database(out, games, summary, board=board, physics=rec.games.physics.params,
                   rules=rec.games.rules)
    write_csv_atomic(out / "attempts.csv", attempts)


def report(cfg: RecordConfig, board: Board, games: pd.DataFrame, summary: pd.DataFrame,
           attempts: pd.DataFrame, session: tuple[int, int]) -> str:
    """Markdown: the recorded database beside the paper's description of its human games."""
    t = summary.time_s
    sd = t.std(ddof=1) if len(t) > 1 else 0.0
    return "\n".join([
        "# Recorded games (`maze record`)",
        "",
        f"Board `{cfg.board}` ({board.spec.name}): {len(summary)} games kept of "
        f"{len(attempts)} played (this session: {session[0]} of {session[1]}). Every game "
        "played, kept or not, is in `attempts.csv`.",
        "",
        "| | paper (human) | ours (recorded) |",
        "|---|---|---|",
        f"| games | 50 | {len(summary)} |",
        f"| falls in database | 0 | {int(summary.falls.sum())} |",
        f"| time to goal (s) | 20-26 | {t.min():.1f}-{t.max():.1f} (mean {t.mean():.1f}, "
        f"sd {sd:.1f}) |",
        "",
        f"Wall contact (ground truth from pymunk): {games.contact.mean() * 100:.0f}% of "
        "control steps.",
        "",
        "![games](games.png)",
        "",
    ])


def finish(out: Path, rec: Recorder, cfg: RecordConfig, board: Board,
           previous: Previous) -> None:
    """At the session's end: the log of every game, the report and the games' picture."""
    from experiments.engine import write_csv_atomic, write_text_atomic
    from experiments.maze.plots import plot_games  # matplotlib: only now

    games, summary, attempts = tables(rec, previous)
    write_csv_atomic(out / "attempts.csv", attempts)
    per_game = {g: df[["x_cm", "y_cm", "contact"]].to_numpy() for g, df in games.groupby("game")}
    plot_games(board, per_game, rec.games.path, out / "games.png",
               f"Recorded games: {len(per_game)} on {board.spec.name} (red: wall contact)")
    write_text_atomic(out / "report.md", report(cfg, board, games, summary, attempts,
                                                (len(rec.kept), len(rec.attempts))))


def run_record(cfg: RecordConfig, out: Path, *, config_file: Path, append: bool = False,
               realtime: bool = True,
               on_frame: Callable[[Recorder], None] | None = None) -> str:
    """Open the window, play until the player quits, write what was kept; a line to print.

    Bad input (the board, --out, the database to append to, no pygame or display) raises a
    :class:`ConfigError` before anything is created. A session that keeps no game leaves no
    new folder behind.
    """
    from experiments.engine.session import LOCK_FILE, hold_out_dir

    board = load_board(cfg.board, config_file)
    previous = _previous(out, append, cfg, config_file)
    first = int(previous[1].game.max()) + 1 if previous is not None else 0
    pygame = import_pygame()  # before sim.maze.render, which needs it
    from sim.maze.render import BoardView

    view = BoardView.of(board, cfg.window.px_per_cm, top_px=HUD_PX)
    screen = open_window(view.window_px, f"maze record: {board.spec.name} -> {out}")

    created = not out.exists()
    rec = Recorder(board, cfg.physics, cfg.rules, first_game=first)
    try:
        out.mkdir(parents=True, exist_ok=True)
        with hold_out_dir(out):
            run_loop(screen, rec, view, cfg, realtime=realtime, on_frame=on_frame,
                     on_keep=lambda r: save(out, r, previous, cfg.board))
            if rec.kept or (previous is not None and rec.attempts):
                save(out, rec, previous, cfg.board)
                finish(out, rec, cfg, board, previous)
    finally:
        pygame.display.quit()
        if created and not rec.kept and out.is_dir():
            (out / LOCK_FILE).unlink(missing_ok=True)
            if not any(out.iterdir()):
                out.rmdir()
    played = f"kept {len(rec.kept)} of {len(rec.attempts)} games played"
    if not rec.kept:
        return f"{played}; nothing written" if previous is None else \
            f"{played}; the database in {out} is as it was (attempts.csv logs them)"
    n = len(rec.summary) + (len(previous[1]) if previous is not None else 0)
    return (f"{played}; wrote {out}/{{games.csv,games_summary.csv,{META_FILE},attempts.csv,"
            f"games.png,report.md}} ({n} games in the database)")


def screenshot(path: Path, board_file: str = "configs/mazes/labyrinth.yaml",
               seconds: float = 9.0) -> None:
    """The window *seconds* into a game the simulated teacher plays through the recorder
    (its tilt rates turned into the tilts it asks for), rendered off screen into *path*
    (PNG): the picture in docs/record.md."""
    import pygame

    from sim.maze.render import BoardView
    from sim.maze.teacher import Teacher, TeacherParams

    cfg = RecordConfig(board=board_file)
    board = Board.load(resolve_path(board_file))
    rec = Recorder(board, cfg.physics, cfg.rules)
    rec.start()
    teacher = Teacher(rec.games, TeacherParams(), np.random.default_rng(0))
    target = rec.state[4:6]
    while rec.game_time_s < seconds and rec.phase is Phase.PLAYING:
        target = rec.state[4:6] + teacher.act(rec.state) * rec.dt
        rec.step(target)
    view = BoardView.of(board, cfg.window.px_per_cm, top_px=HUD_PX)
    pygame.font.init()
    surface = pygame.Surface(view.window_px)
    draw_frame(surface, rec, view, cfg, target, background_for(rec, view),
               pygame.font.Font(None, 26))
    path.parent.mkdir(parents=True, exist_ok=True)
    pygame.image.save(surface, str(path))


if __name__ == "__main__":  # python -m experiments.maze.record docs/img/record.png
    screenshot(Path(sys.argv[1] if len(sys.argv) > 1 else "docs/img/record.png"))
