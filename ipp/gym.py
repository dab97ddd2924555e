"""A Gymnasium environment over the one mission loop: ``import ipp.gym`` registers ``gymnasium.make("ipp/Surface-v0")``.

An **episode** is one mission of one UAV (:func:`ipp.mission.run_mission`, through :func:`ipp.fleet.fly` as a sweep
trial flies it: the same world, library, clock, budget, flight check and protocol guard as every planner). At each
replan the mission asks its planner, :class:`EnvPlanner`, for a plan; that planner hands the decision to the env (a
thread handshake: the mission runs in a worker thread that waits inside ``plan()`` for :meth:`SurfaceEnv.step`'s
action) and flies the straight-line polynomial (``World.safe_trajectory``) from the UAV's pose to the chosen library
viewpoint. There is no second mission loop: the env only reads the map while the mission waits for it.

- **Observation** (a Dict): the map's ``mean`` and ``variance`` per facet (F,), the UAV's ``pose`` (4,) ``[x, y, z,
  yaw]`` (yaw wrapped into (-π, π]) and the ``remaining`` budget (1,) in s; float32.
- **Action**: ``Discrete(L)``, the index of the next library viewpoint (``World.library``).
- **Mask** (``info["action_mask"]``, int8 (L,), and :meth:`SurfaceEnv.action_masks`): 1 where the viewpoint is
  within ``max_range`` m and in line of sight of the pose (:meth:`ipp.planners.base.World.reachable`, the same rule
  as the greedy's and the random planner's candidates). An unreachable action is, with ``unreachable="nearest"``
  (default), replaced by the reachable viewpoint nearest to it (ties: lower index), a counted fallback (one line of
  the trial's ``planner_notes``, ``info["flown"]`` != the action, ``info["unreachable_actions"]`` counts them); with
  ``unreachable="raise"`` the step raises a ValueError and the episode is over.
- **Reward**: Tr(P) before the step minus Tr(P) after it (``metrics.trace``: over the mapped facets by default),
  both as the trial's records compute it; the rewards of an episode sum to the Tr(P) of the first record (the image
  at the start) minus that of the last.
- **Seeding**: ``reset(seed=s, options={"trial": i})`` draws field, prior, noise and planner streams from
  SeedSequence([s, i]) exactly as sweep trial i of seed s (:func:`ipp.trial.trial_streams`); ``reset()`` without a
  seed flies the next trial of the same seed (the first: the configuration's ``seed`` and ``trial``).
- **Records**: with ``results_dir`` set, each finished episode writes its trial file (:func:`ipp.trial.record_trial`,
  the schema and metadata of a sweep trial; planner ``gym-<policy>``), read by ``ipp claims`` and ``ipp report``.
  Its ``plan_s`` is the wall time from the mission's request to the flown plan: the policy's decision included.
"""

from __future__ import annotations

import copy
import datetime
import queue
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

try:
    import gymnasium
    from gymnasium import spaces
except ImportError as error:  # pragma: no cover - the gym extra is missing
    raise ImportError("ipp.gym needs gymnasium, expected it installed: pip install 'ipp[gym]'") from error

from ipp import records, ties
from ipp.planners.base import Objective, World, stranded
from ipp.trajectory import wrap_angle

ENV_ID = "ipp/Surface-v0"
UNREACHABLE = ("nearest", "raise")
"""What an action outside the mask does: fly to the nearest reachable viewpoint (a counted fallback) | raise."""
CHOICES = ("field", "prior", "map", "planner")
"""The record labels an episode takes from its composed configuration's group choices (as a sweep trial's)."""


class _Abandoned(Exception):
    """The env was reset or closed while its mission waited for an action: the mission thread ends, nothing written."""


@dataclass
class Decision:
    """What the mission asks at a replan: the map ``gmap`` as it is (READ ONLY), the UAV's ``pose`` (4,), the
    ``elapsed`` and ``remaining`` budget (s) and the ``mask`` (L,) bool of reachable viewpoints."""

    gmap: object
    pose: np.ndarray
    elapsed: float
    remaining: float
    mask: np.ndarray


class _Channel:
    """The handshake between the mission thread (asks, waits) and the env (answers): one message at a time."""

    def __init__(self):
        self.asks: queue.Queue = queue.Queue(maxsize=1)  # ("decide", Decision) | ("done", result) | ("error", e)
        self.answers: queue.Queue = queue.Queue(maxsize=1)  # an action (int) | _Abandoned

    def decide(self, decision: Decision) -> int:
        self.asks.put(("decide", decision))
        answer = self.answers.get()
        if answer is _Abandoned:
            raise _Abandoned
        return answer


@dataclass
class EnvPlanner:
    """The planner of an env-driven mission: each ``plan()`` asks the env (``channel``) for the next library viewpoint
    and flies there in one segment (``World.safe_trajectory``; a repair is a counted note). ``max_range`` (m) and the
    mask rule: :meth:`World.reachable`; ``unreachable`` (:data:`UNREACHABLE`): what an action outside it does."""

    name: str = "gym-agent"
    max_range: float = 16.0
    unreachable: str = "nearest"
    notes: list[str] = field(default_factory=list, init=False, repr=False)  # the last plan's fallbacks
    flown: int = field(default=-1, init=False, repr=False)  # the viewpoint the last plan flies to
    channel: _Channel | None = field(default=None, init=False, repr=False)

    def __post_init__(self):
        if not self.max_range > 0:
            raise ValueError(f"ipp.gym: max_range={self.max_range!r}, expected a positive number of m")
        if self.unreachable not in UNREACHABLE:
            raise ValueError(f"ipp.gym: unreachable={self.unreachable!r}, expected one of {', '.join(UNREACHABLE)}")

    def plan(self, world: World, gmap, start: np.ndarray, elapsed: float, remaining: float,
             rng: np.random.Generator):
        self.notes = []
        mask = world.reachable(start, self.max_range)
        if not mask.any():
            raise stranded(self.name, start, self.max_range)
        action = self.channel.decide(Decision(gmap, np.array(start, dtype=float), elapsed, remaining, mask))
        target = action
        if not mask[action]:
            if self.unreachable == "raise":
                raise ValueError(f"ipp.gym: action {action} (library viewpoint at "
                                 f"{np.round(world.library.positions[action], 2).tolist()}) is not within max_range "
                                 f"{self.max_range:g} m and in line of sight of {np.round(start, 2).tolist()}, "
                                 "expected an action of info['action_mask']")
            target = nearest_reachable(world, mask, action)
            self.notes.append(f"{self.name}: action {action} unreachable (not within max_range {self.max_range:g} m "
                              f"and in line of sight), flew to the nearest reachable viewpoint {target}")
        trajectory, note = world.safe_trajectory(np.array([start, world.library.poses[target]]))
        self.notes += [note] if note else []
        self.flown = target
        return trajectory


def nearest_reachable(world: World, mask: np.ndarray, action: int) -> int:
    """The reachable (``mask`` (L,)) library viewpoint nearest in position to viewpoint ``action``, ties to the lower
    index (:func:`ipp.ties.argleast`)."""
    choices = np.flatnonzero(mask)
    distances = np.linalg.norm(world.library.positions[choices] - world.library.positions[action], axis=1)
    return int(choices[ties.argleast(distances)])


def compose(overrides: list[str]):
    """The configuration of ``overrides`` as a sweep composes it (Hydra's node kept: its group choices name the
    trial's labels and file)."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_module

    with initialize_config_module(config_module="ipp.conf", version_base="1.3"):
        return hydra_compose("config", list(overrides), return_hydra_config=True)


def _fly(channel: _Channel, cfg, world: World, planner: EnvPlanner, prior, truth: np.ndarray, streams: dict,
         trace: str) -> None:
    """The mission thread: the sweep's mission (:func:`ipp.fleet.fly`), its result or error handed to the env."""
    from ipp.fleet import fly

    try:
        result = fly(cfg, world, planner, prior, truth, streams, trace=trace)
    except _Abandoned:
        return
    except BaseException as error:  # the env raises it in step()
        channel.asks.put(("error", error))
        return
    channel.asks.put(("done", result))


class SurfaceEnv(gymnasium.Env):
    """``ipp/Surface-v0`` (module docstring). ``scene``, ``prior`` (config options), ``budget`` (s; None: the
    scene's, the paper's 120 s on the tank) and ``overrides`` (more ``key=value`` of the sweep's configuration, e.g.
    ``scene.facets=400``) compose the mission as ``ipp sweep`` would; ``policy`` names the planner ``gym-<policy>``
    in the records; ``max_range`` (m, the greedy's and random's 16 m) and ``unreachable`` (:data:`UNREACHABLE`) are
    the mask rule; ``results_dir``: where finished episodes write their trial files (None: nowhere)."""

    metadata = {"render_modes": []}

    def __init__(self, scene: str = "cylinder", prior: str = "mgp", budget: float | None = None,
                 overrides: tuple[str, ...] | list[str] = (), policy: str = "agent", max_range: float = 16.0,
                 unreachable: str = "nearest", results_dir: str | Path | None = None):
        from omegaconf import OmegaConf, open_dict

        from ipp.config import build_scene, effective
        from ipp.trial import build_world, mission_settings

        given = [f"scene={scene}", f"prior={prior}", *([] if budget is None else [f"budget={float(budget)}"]),
                 *overrides]
        cfg = compose(given)
        if int(cfg.fleet.size) != 1 or bool(cfg.prior.learn):
            raise ValueError(f"ipp.gym: fleet.size={cfg.fleet.size!r}, prior.learn={cfg.prior.learn!r}, expected "
                             "1 and false (an episode flies one UAV on fixed hyperparameters)")
        planner = EnvPlanner(name=f"gym-{policy}", max_range=float(max_range), unreachable=unreachable)
        with open_dict(cfg):
            # the policy's name is the option (records, file name), not a setting: claims pair gym-a with gym-b
            cfg.planner = OmegaConf.create({"_target_": f"{__name__}.EnvPlanner", "max_range": planner.max_range,
                                            "unreachable": unreachable})
            cfg.hydra.runtime.choices.planner = planner.name
        cfg = effective(cfg)  # what the trial records is what it flies (a planners.all.max_range applied)
        self.cfg, self.policy = cfg, planner.name
        self.results_dir = None if results_dir is None else Path(results_dir).expanduser().absolute()
        self.scene = build_scene(cfg)
        self.world = build_world(cfg, self.scene)
        self.trace_kind = mission_settings(cfg)[1]
        self.budget = float(cfg.budget)
        faces, box = self.scene.n_facets, self.world.esdf.box
        low = np.append(np.asarray(box[0]) - ties.LENGTH_ATOL, -np.pi).astype(np.float32)
        high = np.append(np.asarray(box[1]) + ties.LENGTH_ATOL, np.pi).astype(np.float32)
        self.observation_space = spaces.Dict({
            "mean": spaces.Box(-np.inf, np.inf, (faces,), np.float32),
            "variance": spaces.Box(0.0, np.inf, (faces,), np.float32),
            "pose": spaces.Box(low, high, (4,), np.float32),
            "remaining": spaces.Box(0.0, np.float32(self.budget), (1,), np.float32)})
        self.action_space = spaces.Discrete(len(self.world.library))
        self._seed, self._trial, self._episodes = int(cfg.seed), int(cfg.trial), 0
        self._thread: threading.Thread | None = None
        self._channel: _Channel | None = None
        self._decision: Decision | None = None
        self._episode: dict = {}

    # -- the episode ------------------------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """A new mission: seed ``seed`` (None: the same as before), trial ``options["trial"]`` (default: 0 after a
        seed, else the next trial). Abandons a mission still flying (nothing written)."""
        from omegaconf import open_dict

        from ipp.cache import cache_lookups, one_off_seconds
        from ipp.config import config_hash, trial_stem
        from ipp.provenance import machine_load
        from ipp.trial import build_truth_and_prior, trial_streams

        super().reset(seed=seed)
        self._abandon()
        trial = (options or {}).get("trial")
        if seed is not None:
            self._seed, self._trial = int(seed), 0
        elif self._episodes:
            self._trial += 1
        if trial is not None:
            if isinstance(trial, bool) or not isinstance(trial, int | np.integer) or trial < 0:
                raise ValueError(f"ipp.gym: options['trial']={trial!r}, expected a non-negative int")
            self._trial = int(trial)
        self._episodes += 1
        cfg = copy.deepcopy(self.cfg)
        with open_dict(cfg):
            cfg.seed, cfg.trial = self._seed, self._trial
        started, lookups, one_off = time.perf_counter(), cache_lookups(), one_off_seconds()
        started_utc = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
        digest = config_hash(cfg)
        target = None if self.results_dir is None else self.results_dir / f"{trial_stem(cfg, digest)}.parquet"
        if target is not None and records.is_complete(target):
            raise ValueError(f"ipp.gym: {target} is already a complete trial, expected a new (seed, trial), policy "
                             "name or results_dir (an episode never replaces a trial file)")
        streams = trial_streams(cfg.seed, cfg.trial, fixed_field=cfg.field.fixed)
        truth, prior = build_truth_and_prior(cfg, self.scene, streams)
        planner = EnvPlanner(name=self.policy, max_range=float(cfg.planner.max_range),
                             unreachable=str(cfg.planner.unreachable))  # the recorded settings (effective)
        planner.channel = self._channel = _Channel()
        self._episode = {"cfg": cfg, "digest": digest, "target": target, "truth": truth, "prior": prior,
                         "planner": planner, "started": started, "started_utc": started_utc, "lookups": lookups,
                         "one_off": one_off, "unreachable": 0, "load_start": machine_load()}
        self._thread = threading.Thread(target=_fly, daemon=True, name=f"ipp.gym trial {self._trial}",
                                        args=(self._channel, cfg, self.world, planner, prior, truth, streams,
                                              self.trace_kind))
        self._thread.start()
        kind, payload = self._channel.asks.get()
        if kind != "decide":
            self._finish()
            raise payload if kind == "error" else RuntimeError("ipp.gym: the mission ended before its first replan")
        self._decision = payload
        return self._observation(), self._info(flown=None)

    def step(self, action):
        """Fly to library viewpoint ``action``; returns (observation, reward, terminated, truncated, info)."""
        if self._decision is None:
            raise RuntimeError("ipp.gym: step() without a mission in flight, expected reset() first")
        if not self.action_space.contains(action):
            raise ValueError(f"ipp.gym: action={action!r}, expected an int in [0, {self.action_space.n})")
        action = int(action)
        before, planner = self._trace(self._decision.gmap), self._episode["planner"]
        self._episode["unreachable"] += int(not self._decision.mask[action])
        self._decision = None
        self._channel.answers.put(action)
        kind, payload = self._channel.asks.get()
        if kind == "error":
            self._finish()
            raise payload
        if kind == "decide":
            self._decision = payload
            return self._observation(), before - self._trace(payload.gmap), False, False, self._info(planner.flown)
        result = payload
        self._finish()
        self._episode["result"] = result
        if self._episode["target"] is not None:
            self._write(result)
        end_t, *pose = result.path[-1]
        observation = self._as_observation(result.final_map, np.asarray(pose), self.budget - end_t)
        info = {**self._info(planner.flown), "planner_notes": list(result.planner_notes),
                "fallbacks": result.fallbacks, "records": result.records, "file": self._episode["target"]}
        return observation, before - self._trace(result.final_map), True, False, info

    def close(self):
        self._abandon()
        super().close()

    def __del__(self):  # a mission thread waiting for an action ends with its env
        try:
            self._abandon()
        except Exception:  # noqa: BLE001 (interpreter shutdown: nothing left to end)
            pass

    # -- what the agent sees -----------------------------------------------------------------------------------

    def action_masks(self) -> np.ndarray:
        """(L,) bool: the viewpoints reachable now (all False with no decision pending)."""
        if self._decision is None:
            return np.zeros(self.action_space.n, dtype=bool)
        return self._decision.mask.copy()

    def one_step_gains(self) -> np.ndarray:
        """(L,) the Tr(P) reduction (the fast Eq. 5 gain, :class:`ipp.planners.base.Objective`) of flying to each
        reachable viewpoint now, images on the mission's clock within the remaining budget; NaN where unreachable.
        Over the mapped facets: with ``metrics.trace=mapped`` (the default) it is the reward that action earns, up to
        round-off (the env flies on fixed hyperparameters)."""
        decision = self._decision
        if decision is None:
            raise RuntimeError("ipp.gym: one_step_gains() without a mission in flight, expected reset() first")
        objective = Objective(self.world, decision.gmap, decision.elapsed, decision.remaining, collision_weight=0.0)
        choices = np.flatnonzero(decision.mask)
        plans = [self.world.safe_trajectory(np.array([decision.pose, self.world.library.poses[a]]))[0]
                 for a in choices]
        gains = np.full(self.action_space.n, np.nan)
        gains[choices] = [evaluation.gain for evaluation in objective.evaluate_many(plans)]
        return gains

    def _trace(self, gmap) -> float:
        return float(gmap.trace() if self.trace_kind == "mapped" else gmap.trace_all())

    def _observation(self) -> dict:
        decision = self._decision
        return self._as_observation(decision.gmap, decision.pose, decision.remaining)

    def _as_observation(self, gmap, pose: np.ndarray, remaining: float) -> dict:
        pose = np.append(np.asarray(pose, dtype=float)[:3], wrap_angle(float(pose[3])))
        return {"mean": np.asarray(gmap.mean, dtype=np.float32), "variance": np.asarray(gmap.variance, np.float32),
                "pose": pose.astype(np.float32), "remaining": np.array([max(remaining, 0.0)], dtype=np.float32)}

    def _info(self, flown: int | None) -> dict:
        decision = self._decision
        mask = self.action_masks().astype(np.int8)
        return {"action_mask": mask, "flown": flown, "unreachable_actions": self._episode["unreachable"],
                "t": None if decision is None else decision.elapsed, "seed": self._seed, "trial": self._trial,
                "trace": None if decision is None else self._trace(decision.gmap)}

    # -- the mission thread and the records --------------------------------------------------------------------

    def _abandon(self) -> None:
        """End a mission waiting for an action (its thread raises :class:`_Abandoned` inside ``plan()``)."""
        if self._thread is not None and self._thread.is_alive() and self._decision is not None:
            self._channel.answers.put(_Abandoned)
        self._finish()

    def _finish(self) -> None:
        if self._thread is not None:
            self._thread.join()
        self._thread, self._decision = None, None

    def _write(self, result) -> None:
        from ipp.provenance import code_version
        from ipp.trial import record_trial

        e = self._episode
        choices = {group: str(e["cfg"].hydra.runtime.choices[group]) for group in CHOICES}
        record_trial(e["cfg"], e["target"], e["digest"], code_version(), self.scene, e["truth"], e["prior"],
                     e["planner"], result, e["started"], e["started_utc"], e["lookups"], e["one_off"], choices,
                     load_start=e["load_start"])


if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point=f"{__name__}:SurfaceEnv", nondeterministic=False)
