"""Gymnasium environments, one per scenario, over the same kernels as the batched simulator (B = 1).

Registered as colson/CircleCrossing-v0, colson/SquareCrossing-v0, colson/Corridor-v0, colson/Companion-v0 and
colson/CorridorCompanion-v0. Observations are a Dict of the policy features (robot, humans, mask); the robot
position, and where they exist the nearest wall point and the companion target's previous position, go in
`info`. Timeout is truncation.

Registration. Gymnasium 1.x has no plugin mechanism: 0.26-0.29 loaded the `gymnasium.envs` entry points of
installed packages when gymnasium was imported, 1.0 removed that, and no entry point is read any more (the
installed 1.x's `gymnasium/envs/registration.py` imports a module only for the `module:` prefix of an id).
So after `pip install colson-nav` alone:

- `gym.make("colson.envs:colson/CircleCrossing-v0")` and `gym.make_vec("colson.envs:colson/CircleCrossing-v0",
  num_envs=N)` work in a fresh interpreter, with no import of ours: Gymnasium imports the module named before
  the colon, which registers every id (Gymnasium's documented way for third-party environments);
- after `import colson.envs` (or `gym.register_envs(colson.envs)`), the plain ids work too;
- a plain `gym.make("colson/CircleCrossing-v0")` without either raises NamespaceNotFound, and nothing that
  Gymnasium 1.x documents can change that.

Rendering: `render_mode="rgb_array"` gives the current state as a (H, W, 3) uint8 frame (robot, pedestrians,
goal and walls, drawn as in colson.eval.render); "human" shows the same picture in a matplotlib window at
`metadata["render_fps"]` = 1 / dt frames per second (with a non-interactive backend such as Agg it only paces).

Vectorisation: `gym.make_vec(id, num_envs=B)` (or `vectorization_mode="vector_entry_point"`) gives
`colson.vector_env.CrowdNavVectorEnv`, the batched simulator as a `gymnasium.vector.VectorEnv` with same-step
autoreset; `vectorization_mode="sync"` or "async" gives Gymnasium's loops over this class instead.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from colson.sim.crowd import Crowd, write_episode
from colson.sim.scenarios import generate
from colson.sim.state import HUMAN_DIM, ROBOT_DIM, SPLIT_SIZE, SPLITS, Observation, Outcome, SimParams

ENV_IDS = {
    "circle_crossing": "colson/CircleCrossing-v0",
    "square_crossing": "colson/SquareCrossing-v0",
    "corridor": "colson/Corridor-v0",
    "companion": "colson/Companion-v0",
    "corridor_companion": "colson/CorridorCompanion-v0",
}

RENDER_MODES = ["human", "rgb_array"]
FRAME_SIZE = (480, 480)
"""(H, W) of an rgb_array frame, in pixels."""


def observation_space(params: SimParams) -> spaces.Dict:
    """The single environment's observation space: robot (5,), humans (N, 4), mask (N,)."""
    n = params.num_humans
    big = np.float32(1e3)
    return spaces.Dict({
        "robot": spaces.Box(-big, big, (ROBOT_DIM,), np.float32),
        "humans": spaces.Box(-big, big, (n, HUMAN_DIM), np.float32),
        "mask": spaces.MultiBinary(n),
    })


def action_space(params: SimParams) -> spaces.Box:
    """The single environment's action space: a holonomic velocity (m/s), or unicycle (speed, turn)."""
    v, rot = params.robot_v_pref, params.max_rotation
    if params.kinematics == "holonomic":
        return spaces.Box(-v, v, (2,), np.float64)
    return spaces.Box(np.array([-v, -rot]), np.array([v, rot]), (2,), np.float64)


def _check_render_mode(render_mode: str | None) -> None:
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise ValueError(f"render_mode must be one of {', '.join(RENDER_MODES)} or None; got {render_mode!r}")


class CrowdNavEnv(gym.Env):
    """One crowd-navigation episode at a time.

    `reset(seed=s)` starts the case sequence of training seed s; `reset(options={"case": i, "split": "test"})`
    plays a specific case (test case i is the paper's).

    Args:
        params: the episode distribution (SimParams() by default).
        render_mode: None, "rgb_array" or "human" (see the module docstring).
        **overrides: SimParams fields to replace.
    """

    metadata = {"render_modes": RENDER_MODES, "render_fps": 1.0 / SimParams().dt}

    def __init__(self, params: SimParams | None = None, render_mode: str | None = None, **overrides):
        self.params = (params or SimParams()).replace(**overrides) if overrides else (params or SimParams())
        _check_render_mode(render_mode)
        self.render_mode = render_mode
        self.metadata = {**type(self).metadata, "render_fps": 1.0 / self.params.dt}
        self.crowd = Crowd(self.params)
        self.observation_space = observation_space(self.params)
        self.action_space = action_space(self.params)
        self._state = None
        self._next_case = 0
        self._split = "train"
        self._frame = None  # the figure rgb_array frames are drawn on, made at the first render
        self._window = None  # the pyplot figure of render_mode "human"

    def _obs(self):
        o = self.crowd.observe(self._state)
        obs = {"robot": o.robot[0], "humans": o.humans[0], "mask": o.mask[0].astype(np.int8)}
        info = {"robot_pos": o.robot_pos[0], "case": int(self._state.case[0]), "split": self._split}
        if len(self.crowd.segments):
            info["wall_point"] = o.wall_point[0]
        if self._state.target[0] >= 0:
            info["target_prev_pos"] = o.target_prev_pos[0]
        return obs, info

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = options or {}
        if seed is not None:
            self._next_case = (seed * 10**7) % SPLIT_SIZE["train"]
            self._split = "train"
        split = options.get("split", self._split)
        if split not in SPLITS:
            raise ValueError(f"options['split'] must be one of {', '.join(SPLITS)}; got {split!r}")
        if "case" in options:
            case = int(options["case"])
        else:
            case = self._next_case % SPLIT_SIZE[split]
            self._next_case += 1
        self._split = split
        episode = generate(self.params, split, case)
        if self._state is None:
            self._state = self.crowd.initial_state([episode], np.array([case]), self.params.num_humans)
        else:
            write_episode(self._state, 0, episode)
            self._state.case[0] = case
        for scene in (self._frame, self._window):
            if scene is not None:
                scene.new_episode(self._state)
        if self.render_mode == "human":
            self.render()
        return self._obs()

    def step(self, action):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        out = self.crowd.step(self._state, np.asarray(action, dtype=np.float64).reshape(1, 2))
        obs, info = self._obs()
        info.update(outcome=Outcome(int(out.outcome[0])).name.lower(), collision_kind=int(out.collision_kind[0]),
                    dmin=float(out.dmin[0]), danger=bool(out.danger[0]))
        if self.render_mode == "human":
            self.render()
        return obs, float(out.reward[0]), bool(out.terminated[0]), bool(out.truncated[0]), info

    def render(self) -> np.ndarray | None:
        """The current state: a (H, W, 3) uint8 frame for "rgb_array" (FRAME_SIZE; before the first reset only
        the walls), the window updated for "human" (returns None), nothing without a render mode."""
        if self.render_mode == "rgb_array":
            if self._frame is None:
                self._frame = _Scene(self.crowd, self.params, _agg_figure())
                if self._state is not None:
                    self._frame.new_episode(self._state)
            return self._frame.draw(self._state)
        if self.render_mode == "human":
            if self._window is None:
                import matplotlib.pyplot as plt  # only here: pyplot picks a GUI backend

                fig = plt.figure(figsize=(FRAME_SIZE[1] / 100, FRAME_SIZE[0] / 100), dpi=100)  # one per env
                fig.canvas.manager.set_window_title(f"colson {self.params.scenario}")
                self._window = _Scene(self.crowd, self.params, fig)
                if self._state is not None:
                    self._window.new_episode(self._state)
                fig.show(warn=False)  # warn=False: headless (Agg) is a supported use, not a mistake
            self._window.draw(self._state, to_array=False)
            # A GUI backend processes its events for one frame; the Agg backend's base loop just sleeps.
            self._window.fig.canvas.start_event_loop(1.0 / self.metadata["render_fps"])
        return None

    def close(self) -> None:
        if self._window is not None:
            import matplotlib.pyplot as plt

            plt.close(self._window.fig)
            self._window = None
        self._frame = None

    def orca_action(self) -> np.ndarray:
        """The ORCA robot's action now, (2,)."""
        return self.crowd.orca_actions(self._state)[0]


def _agg_figure():
    from colson.eval.render import _figure  # an Agg canvas of its own: never touches pyplot's backend

    return _figure((FRAME_SIZE[1] / 100, FRAME_SIZE[0] / 100))


class _Scene:
    """The artists of one picture of the current state, made once and moved each frame (as `animate` does);
    colours and wall drawing are colson.eval.render's."""

    def __init__(self, crowd: Crowd, params: SimParams, fig):
        from matplotlib.patches import Circle

        from colson.eval import render

        self.fig, self.render = fig, render
        self.fig.set_dpi(100)
        ax = self.ax = fig.add_axes((0.13, 0.1, 0.84, 0.86))  # fixed, so that every frame has the same shape
        render._draw_walls(ax, SimpleNamespace(wall_polygons=crowd.walls.polygons))  # reads only that field
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.grid(alpha=0.2)
        n = params.num_humans
        self.humans = [ax.add_patch(Circle((0.0, 0.0), params.human_radius, facecolor="none", lw=1.5, zorder=3,
                                           visible=False)) for _ in range(n)]
        self.robot = ax.add_patch(Circle((0.0, 0.0), params.robot_radius, facecolor=render.ROBOT_COLOR,
                                         edgecolor=render.ROBOT_EDGE, zorder=5, visible=False))
        self.goal = ax.plot([], [], ls="none", marker="*", ms=15, mfc=render.ROBOT_COLOR, mec=render.ROBOT_EDGE,
                            zorder=7)[0]
        self.clock = ax.text(0.02, 0.98, "", transform=ax.transAxes, ha="left", va="top", fontsize=10)
        self._walls = [np.asarray(p, dtype=np.float64) for p in crowd.walls.polygons]
        self._limits(np.zeros((1, 2)))

    def _limits(self, points: np.ndarray) -> None:
        allp = np.concatenate([points] + self._walls)  # (P, 2)
        lo, hi = allp.min(axis=0) - 1.0, allp.max(axis=0) + 1.0
        self.ax.set_xlim(lo[0], hi[0])
        self.ax.set_ylim(lo[1], hi[1])

    def new_episode(self, state) -> None:
        """Fix the view on the episode's starts and goals, and colour the pedestrians (red target, as in render)."""
        m = state.human_mask[0]
        self._limits(np.concatenate([state.robot_pos[:1], state.robot_goal[:1], state.human_pos[0, m],
                                     state.human_goal[0, m]]))
        self.goal.set_data([state.robot_goal[0, 0]], [state.robot_goal[0, 1]])
        target, palette = int(state.target[0]), self.render._PALETTE
        for i, circle in enumerate(self.humans):
            if target >= 0:
                circle.set_edgecolor(self.render.TARGET_COLOR if i == target else self.render.OTHER_COLOR)
            else:
                circle.set_edgecolor(palette[i % len(palette)])

    def draw(self, state, to_array: bool = True) -> np.ndarray | None:
        if state is not None:
            for i, circle in enumerate(self.humans):
                circle.center = state.human_pos[0, i]
                circle.set_visible(bool(state.human_mask[0, i]))
            self.robot.center = state.robot_pos[0]
            self.robot.set_visible(True)
            self.clock.set_text(f"case {int(state.case[0])}   t = {float(state.time[0]):.2f} s")
        if not to_array:
            self.fig.canvas.draw_idle()
            return None
        self.fig.canvas.draw()
        return np.asarray(self.fig.canvas.buffer_rgba())[..., :3].copy()  # (H, W, 3) uint8


def observation_from_gym(obs: Mapping, info: Mapping | None = None) -> Observation:
    """A Gymnasium observation of `CrowdNavEnv` or `CrowdNavVectorEnv` as a `colson.sim.state.Observation`.

    Args:
        obs: {"robot": (5,), "humans": (N, 4), "mask": (N,)} of the single env, or the same with a leading B axis
            of the vector env.
        info: the info returned with `obs` (optional): its robot_pos, wall_point and target_prev_pos, which
            guidance needs and plain acting does not, are used where present.

    Returns:
        `Observation` with B = 1 for a single observation, B otherwise; without info, robot_pos is zeros (the
        features are relative to the robot) and wall_point and target_prev_pos are NaN (none).
    """
    if not isinstance(obs, Mapping) or not {"robot", "humans", "mask"} <= obs.keys():
        raise TypeError("obs must be a colson Gymnasium observation, a dict with keys robot, humans and mask; "
                        f"got {type(obs).__name__}")
    robot = np.asarray(obs["robot"])
    if robot.ndim not in (1, 2) or robot.shape[-1] != ROBOT_DIM:
        raise ValueError(f"obs['robot'] must have shape ({ROBOT_DIM},) or (B, {ROBOT_DIM}); got {robot.shape}")
    single = robot.ndim == 1
    b = 1 if single else robot.shape[0]

    def rows(name, value, trailing):  # the value with its leading B axis, or a ValueError
        a = np.asarray(value)
        a = a[None] if single else a
        if a.ndim != 1 + trailing or a.shape[0] != b:
            want = "no batch axis" if single else f"a leading axis of {b}"
            raise ValueError(f"{name} must have {trailing + (not single)} axes ({want}, as obs['robot'] "
                             f"{robot.shape}); got shape {np.shape(value)}")
        return a

    humans = rows("obs['humans']", obs["humans"], 2)  # (B, N, 4)
    mask = rows("obs['mask']", obs["mask"], 1)  # (B, N)
    if mask.dtype != np.bool_ and not (mask.dtype.kind in "iu" and np.isin(mask, (0, 1)).all()):
        got = f"values {np.unique(mask)[:4].tolist()}" if mask.dtype.kind in "iu" else f"dtype {mask.dtype}"
        raise ValueError(f"obs['mask'] must hold 0 or 1 (1 for a real pedestrian); got {got}")
    info = info or {}
    extras = {}
    for key, default in (("robot_pos", 0.0), ("wall_point", np.nan), ("target_prev_pos", np.nan)):
        extras[key] = (rows(f"info[{key!r}]", info[key], 1).astype(np.float64) if key in info
                       else np.full((b, 2), default))
    return Observation(robot=(robot[None] if single else robot).astype(np.float32),
                       humans=humans.astype(np.float32), mask=mask.astype(bool), **extras)


def _make(scenario: str):
    def factory(render_mode: str | None = None, **kwargs):
        return CrowdNavEnv(SimParams.for_scenario(scenario, **kwargs), render_mode=render_mode)

    factory.metadata = CrowdNavEnv.metadata  # lets gym.make check render modes (and wrap rgb_array_list)
    return factory


def _make_vec(scenario: str):
    def factory(num_envs: int = 1, split: str = "train", first_case: int = 0, render_mode: str | None = None,
                **kwargs):
        from colson.vector_env import CrowdNavVectorEnv  # imports this module: load it only when asked

        if render_mode is not None:
            raise ValueError(f"the vector env does not render (render_mode must be None; got {render_mode!r}); "
                             "render a single env, gym.make(id, render_mode='rgb_array')")

        return CrowdNavVectorEnv(SimParams.for_scenario(scenario, **kwargs), num_envs, split=split,
                                 first_case=first_case)

    return factory


def register_all() -> None:
    """Register every scenario's id (idempotent); importing this module calls it."""
    for scenario, env_id in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=_make(scenario), vector_entry_point=_make_vec(scenario),
                         max_episode_steps=None)


register_all()
