"""``collect-expert``: run the expert on many tasks and write the episodes as sharded Parquet.

With ``ground`` the expert acts through the geometry (``symplan.geometry``): every action is
carried out by the robot in the episode's PyBullet scene, a geometric failure is recorded as a
step (``valid`` false, ``ground_failure`` its kind) and the expert replans around it
(``GroundedExpert``); the step rows gain the base path, the arm trajectory, object and robot
poses, and with ``render`` the egocentric RGB-D frame (``grounded_columns``, docs/dataset.md).
Each worker builds its own PyBullet client per episode; nothing is shared between processes.

Episode ``i`` of a collection is task ``i`` of the split's stream for ``seed``
(``TaskSampler.task(split, i, seed)``, drawn from ``default_rng([seed, i])``) and the expert is
deterministic, so a shard's rows depend on nothing but the settings and its index: any worker,
any executor, any number of interruptions give the same files. Shards are the unit of work and of
resumption; see ``shards.py`` for why a kill never corrupts anything.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa

from symplan.data import records
from symplan.data.executors import Executor, SerialExecutor
from symplan.data.records import EPISODE_SCHEMA, STEP_SCHEMA, episode_id
from symplan.data.shards import (
    EPISODES_DIR,
    MANIFEST,
    STEPS_DIR,
    Manifest,
    parquet_bytes,
    remove_leftovers,
    write_shard,
)
from symplan.envs.household import HouseholdEnv
from symplan.errors import InputError, SymplanError
from symplan.world.datafiles import HOUSEHOLD_DIR
from symplan.world.expert import (
    Expert,
    ExpertConfig,
    ExpertError,
    PlanningContext,
    oracle_plan,
    short_action,
)
from symplan.world.simulator import HouseholdWorld, parse_action

DEFAULT_SHARD_SIZE = 100

# The grounded columns (docs/dataset.md, "Grounded columns"): added after the documented ones
# when a collection is made with ``ground`` (and ``render``), so a reader of the symbolic
# columns never sees a difference.
_VEC = pa.float32()
GROUND_STEP_FIELDS = [
    pa.field("ground_ok", pa.bool_()),
    pa.field("ground_failure", pa.string()),
    pa.field("ground_reason", pa.string()),
    pa.field("ground_decision", pa.string()),
    pa.field("base_path", pa.list_(pa.list_(_VEC, 3))),
    pa.field("arm_trajectory", pa.list_(pa.list_(_VEC, 8))),
    pa.field("object_ids", pa.list_(pa.string())),
    pa.field("object_poses", pa.list_(pa.list_(_VEC, 7))),
    pa.field("robot_base", pa.list_(_VEC, 3)),
    pa.field("robot_lift", _VEC),
    pa.field("robot_arms", pa.list_(_VEC, 14)),
    pa.field("motion_checks", pa.int64()),
    pa.field("ground_disagreements", pa.list_(pa.string())),
]
RENDER_STEP_FIELDS = [
    pa.field("frame_rgb", pa.binary()),
    pa.field("frame_depth", pa.binary()),
]
GROUND_EPISODE_FIELDS = [
    pa.field("ground_failures", pa.int32()),
    pa.field("ground_replans", pa.int32()),
    pa.field("ground_exclusions", pa.list_(pa.string())),
]


def _extend(schema: pa.Schema, fields: list[pa.Field]) -> pa.Schema:
    for f in fields:
        schema = schema.append(f)
    return schema


@dataclass(frozen=True)
class CollectConfig:
    """Everything that determines a collection's contents (picklable: it travels to workers)."""

    split: str = "train"
    episodes: int = 1000
    seed: int = 0
    shard_size: int = DEFAULT_SHARD_SIZE
    expert: ExpertConfig = field(default_factory=ExpertConfig)
    root: str = str(HOUSEHOLD_DIR)
    domain: str = "household"
    ground: bool = False  # act through the geometry (symplan.geometry) and record its columns
    render: tuple[int, int] | None = None  # (width, height) of egocentric frames; needs ground

    def manifest(self) -> Manifest:
        return Manifest(domain=self.domain, split=self.split, episodes=self.episodes,
                        seed=self.seed, shard_size=self.shard_size,
                        max_steps=self.expert.max_steps, planner=self.expert.planner,
                        units_per_plan=self.expert.units_per_plan,
                        world_model=self.expert.world_model, symplan_version=_version(),
                        ground=self.ground,
                        render=f"{self.render[0]}x{self.render[1]}" if self.render else "")

    def schemas(self) -> tuple[pa.Schema, pa.Schema]:
        """The (episodes, steps) schemas: the documented ones, plus the grounded columns."""
        if not self.ground:
            return EPISODE_SCHEMA, STEP_SCHEMA
        steps = GROUND_STEP_FIELDS + (RENDER_STEP_FIELDS if self.render else [])
        return (_extend(EPISODE_SCHEMA, GROUND_EPISODE_FIELDS), _extend(STEP_SCHEMA, steps))


@dataclass
class ShardResult:
    shard: int
    episodes: bytes  # Parquet file contents
    steps: bytes
    num_episodes: int
    successes: int
    num_steps: int
    seconds: float  # wall time in the worker
    cpu_seconds: float  # CPU time of the worker process on this shard


@dataclass
class EpisodeRows:
    episode: dict
    steps: list[dict]


class EpisodeRunner:
    """Runs expert episodes through the Gymnasium env; one per worker (it caches per layout)."""

    def __init__(self, config: CollectConfig) -> None:
        self.config = config
        self.env = HouseholdEnv(config.split, max_steps=config.expert.max_steps,
                                root=config.root)
        self._contexts: dict[int, PlanningContext] = {}
        sampler = self.env.sampler
        self._classes = {p.args[0] for pool in sampler.pools.values() for p in pool
                         if p.relation in ("INSIDE", "ON")}

    def context(self, scene: int) -> PlanningContext:
        if scene not in self._contexts:
            self._contexts[scene] = self.config.expert.context(self.env.sampler.world(scene),
                                                               self._classes)
        return self._contexts[scene]

    def _begin(self, index: int, expert_class: type[Expert]):
        """Reset the env to episode ``index``: ``(task, info, oracle plan, expert)``."""
        cfg, env = self.config, self.env
        task = env.sampler.task(cfg.split, index, cfg.seed)
        _, info = env.reset(seed=index, options={"task": task})
        context = self.context(task.scene)
        oracle = oracle_plan(env.world, env.state, env.goal, cfg.expert, context)
        expert = expert_class(env.world, env.goal, env.state.items, cfg.expert, context,
                              np.random.default_rng([cfg.seed, index]))
        return task, info, oracle, expert

    def episode(self, index: int) -> EpisodeRows:
        if self.config.ground:
            return self.grounded_episode(index)
        cfg, env = self.config, self.env
        task, info, oracle, expert = self._begin(index, Expert)
        view = info["observation"]  # the dict form of env.observation, before each action
        ep_id = episode_id(cfg.split, cfg.seed, index)
        classes = dict(env.state.items)
        history: list[str] = []
        steps: list[dict] = []
        valid, invalid, stop = True, 0, ""
        while not info["success"]:
            if env.steps >= cfg.expert.max_steps:
                stop = "max_steps"
                break
            obs = env.observation
            try:
                action = expert.act(obs, valid)
            except ExpertError as err:  # a bug, but one episode must not end a long run
                stop = f"error: {err}"
                break
            if action is None:
                stop = "no_plan"
                break
            _, reward, terminated, truncated, info = env.step(action)
            valid = info["action_valid"]
            invalid += not valid
            short = short_action(action)
            steps.append(_step_row(ep_id, index, len(steps), env, obs, view, short,
                                   info["action"] or action, classes, history, valid, reward,
                                   info["goal_progress"]))
            history.append(short)
            view = info["observation"]
            if truncated:
                stop = "max_steps"
            if terminated or truncated:
                break
        episode = _episode_row(cfg, index, ep_id, task, env, oracle, steps, history,
                               expert.replans, invalid, stop, info)
        return EpisodeRows(episode, steps)

    def grounded_episode(self, index: int) -> EpisodeRows:
        """An episode whose actions the robot carries out in the PyBullet scene.

        Before each action the egocentric frame is taken (with ``render``: what the agent saw
        when it chose, like the observation columns); the action then goes through
        ``GroundedExecutor.step``. Carried out, it is applied to the env too; refused by the
        geometry, it is a step with ``valid`` false that changes nothing, and the
        ``GroundedExpert`` retries or replans around it; refused symbolically, it goes to the
        env as an invalid action, as without ``ground``.
        """
        from symplan.geometry.executor import GroundedExecutor
        from symplan.geometry.grounded_expert import GroundedExpert

        cfg, env = self.config, self.env
        task, info, oracle, expert = self._begin(index, GroundedExpert)
        world = env.world
        view = info["observation"]
        ep_id = episode_id(cfg.split, cfg.seed, index)
        classes = dict(env.state.items)
        history: list[str] = []
        steps: list[dict] = []
        valid, invalid, stop = True, 0, ""
        try:
            executor = GroundedExecutor(world, env.state, seed=[cfg.seed, index])
        except SymplanError as err:  # the scene cannot be made solid: kept as an error row
            executor, stop = None, f"error: {err}"
        try:
            while executor is not None and not info["success"]:
                if len(steps) >= cfg.expert.max_steps:
                    stop = "max_steps"
                    break
                obs = env.observation
                try:
                    action = expert.act(obs, valid)
                except ExpertError as err:
                    stop = f"error: {err}"
                    break
                if action is None:
                    stop = "no_plan"
                    break
                frame = _frame(executor, cfg.render) if cfg.render else {}
                before = env.state
                try:
                    gstep, _ = executor.step(before, action)
                except SymplanError as err:
                    stop = f"error: {err}"
                    break
                decision = ""
                reward, progress = 0.0, env.progress
                terminated = truncated = False
                if gstep.ok or gstep.kind == "symbolic":
                    _, reward, terminated, truncated, info = env.step(
                        gstep.action if gstep.ok else action)
                    valid = info["action_valid"]
                    progress = info["goal_progress"]
                    pddl = info["action"] or gstep.action
                else:
                    valid = False
                    decision = expert.failed(gstep, before)
                    pddl = gstep.action
                invalid += not valid
                short = short_action(pddl)
                row = _step_row(ep_id, index, len(steps), env, obs, view, short, pddl, classes,
                                history, valid, reward, progress)
                row.update(grounded_columns(gstep, decision), **frame)
                steps.append(row)
                history.append(short)
                view = info["observation"]
                if truncated:
                    stop = "max_steps"
                if terminated or truncated:
                    break
        finally:
            if executor is not None:
                executor.close()
        episode = _episode_row(cfg, index, ep_id, task, env, oracle, steps, history,
                               expert.replans, invalid, stop, info)
        episode.update({
            "ground_failures": len(expert.constraints.failures),
            "ground_replans": expert.geometric_replans,
            "ground_exclusions": [str(e) for e in expert.constraints.exclusions],
        })
        return EpisodeRows(episode, steps)


def _step_row(ep_id: str, index: int, step: int, env: HouseholdEnv, obs, view: dict,
              short: str, pddl: str, classes: dict[str, str], history: list[str], valid: bool,
              reward: float, progress: float) -> dict:
    """A row of ``steps/`` (docs/dataset.md): the observation before the action, the action,
    and what it led to."""
    verb, *objects = parse_action(short)
    return {
        "episode_id": ep_id, "episode_index": index, "step": step,
        "goal": env.goal_text, **records.observation_columns(obs, view),
        "action_text": short, "action_pddl": pddl, "action_verb": verb,
        "action_objects": objects,
        "action_classes": [_class_of(o, classes, env.world) for o in objects],
        "history": list(history), "valid": valid, "reward": reward, "goal_progress": progress,
    }


def _episode_row(cfg: CollectConfig, index: int, ep_id: str, task, env: HouseholdEnv, oracle,
                 steps: list[dict], history: list[str], replans: int, invalid: int, stop: str,
                 info: dict) -> dict:
    """A row of ``episodes/`` (docs/dataset.md) once the episode has ended."""
    success = bool(info["success"])
    goal = env.goal
    return {
        "episode_id": ep_id, "episode_index": index, "split": cfg.split,
        "scene": task.scene, "mode": task.mode, "seed": task.seed, "goal": env.goal_text,
        "goal_predicates": records.goal_predicates(goal), "goal_units": goal.units,
        "num_objects": len(env.state.items), "success": success,
        "num_steps": len(steps), "goal_progress": float(info["goal_progress"]),
        "expert_actions": list(history),
        "oracle_plan": oracle.plan if oracle.solved else [],
        "oracle_plan_length": len(oracle.plan) if oracle.solved else -1,
        "replans": replans, "invalid_actions": invalid,
        "stop_reason": "success" if success else stop,
    }


def grounded_columns(step, decision: str = "") -> dict:
    """The grounded columns of a step row from a ``GroundedStep`` (docs/dataset.md)."""
    poses = step.object_poses
    robot = step.robot or {}
    arms = robot.get("arms", {})
    return {
        "ground_ok": bool(step.ok), "ground_failure": step.kind or "",
        "ground_reason": step.reason or "", "ground_decision": decision,
        "base_path": np.asarray(step.base_path, dtype=np.float32).reshape(-1, 3).tolist(),
        "arm_trajectory": step.arm_trajectory().astype(np.float32).tolist(),
        "object_ids": sorted(poses), "object_poses": [poses[k] for k in sorted(poses)],
        "robot_base": list(robot.get("base", [0.0] * 3)),
        "robot_lift": float(robot.get("lift", 0.0)),
        "robot_arms": list(arms.get("right", [0.0] * 7)) + list(arms.get("left", [0.0] * 7)),
        "motion_checks": int(step.checks),
        "ground_disagreements": list(step.disagreements),
    }


DEPTH_SCALE = 1000.0  # frame_depth: uint16 millimetres


def _frame(executor, size: tuple[int, int]) -> dict:
    """The egocentric RGB-D frame as PNG bytes: RGB 8-bit, depth 16-bit millimetres."""
    from symplan.geometry.executor import head_camera, render_view

    eye, target, up = head_camera(executor.robot)
    view = render_view(executor.geo.client, eye, target, up, size[0], size[1])
    depth = np.clip(np.round(view["depth"] * DEPTH_SCALE), 0, 65535).astype(np.uint16)
    return {"frame_rgb": _png(view["rgb"]), "frame_depth": _png(depth)}


def _png(array: np.ndarray) -> bytes:
    import io

    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(array).save(buf, format="PNG", optimize=False, compress_level=6)
    return buf.getvalue()


def _class_of(name: str, items: dict[str, str], world: HouseholdWorld) -> str:
    if name in items:
        return items[name]
    scene = world.scene
    if scene.is_furniture(name):
        return scene.piece(name).cls.name
    if scene.is_room(name):
        return scene.room(name).cls
    return ""


class ShardWorker:
    """What a worker process holds: an ``EpisodeRunner``; ``run(shard)`` -> ``ShardResult``."""

    def __init__(self, config: CollectConfig) -> None:
        self.config = config
        self.runner = EpisodeRunner(config)

    def run(self, shard: int) -> ShardResult:
        start, cpu = time.perf_counter(), time.process_time()
        manifest = self.config.manifest()
        episodes, steps = [], []
        for index in manifest.shard_range(shard):
            rows = self.runner.episode(index)
            episodes.append(rows.episode)
            steps.extend(rows.steps)
        episode_schema, step_schema = self.config.schemas()
        ep_bytes = parquet_bytes(records.table(episodes, episode_schema))
        st_bytes = parquet_bytes(records.table(steps, step_schema))
        return ShardResult(shard, ep_bytes, st_bytes, len(episodes),
                           sum(e["success"] for e in episodes), len(steps),
                           time.perf_counter() - start, time.process_time() - cpu)


@dataclass(frozen=True)
class WorkerFactory:
    """Picklable: builds a ``ShardWorker`` inside the worker process."""

    config: CollectConfig

    def __call__(self) -> ShardWorker:
        return ShardWorker(self.config)


@dataclass
class Summary:
    episodes: int  # in the whole collection so far
    successes: int
    steps: int
    new_episodes: int  # collected by this run
    seconds: float  # wall time of this run
    skipped_shards: int  # already complete when this run started
    new_steps: int = 0  # steps collected by this run
    cpu_seconds: float = 0.0  # worker CPU time spent on this run's shards

    @property
    def success_rate(self) -> float:
        return self.successes / self.episodes if self.episodes else 0.0

    @property
    def trajectories_per_second(self) -> float:
        return self.new_episodes / self.seconds if self.seconds > 0 else 0.0

    @property
    def steps_per_second(self) -> float:
        return self.new_steps / self.seconds if self.seconds > 0 else 0.0


Progress = Callable[[int, int], None]  # (episodes done, episodes total)


def prepare_output(out: Path, config: CollectConfig, resume: bool) -> Manifest:
    """The manifest to continue from: a fresh one, or the existing one if ``resume``.

    Refuses to write into a directory that holds something else, or a collection with other
    settings, so a typo can never mix two collections or overwrite one.
    """
    out = Path(out)
    wanted = config.manifest()
    if (out / MANIFEST).exists():
        existing = Manifest.load(out)
        if not resume:
            raise InputError("already holds a collection; pass --resume to continue it or "
                             "choose another --out", file=str(out))
        if existing.settings() != wanted.settings():
            diff = {k: (v, wanted.settings()[k]) for k, v in existing.settings().items()
                    if wanted.settings()[k] != v}
            raise InputError("holds a collection with other settings (existing, requested): "
                             + ", ".join(f"{k}={a!r} vs {b!r}" for k, (a, b) in diff.items()),
                             file=str(out / MANIFEST))
        remove_leftovers(out, existing)
        return existing
    if out.exists() and any(p for p in out.iterdir() if p.name not in (EPISODES_DIR, STEPS_DIR)):
        raise InputError("exists and is not empty; choose a new --out", file=str(out))
    out.mkdir(parents=True, exist_ok=True)
    remove_leftovers(out, wanted)
    wanted.save(out)
    return wanted


def collect(config: CollectConfig, out: str | Path, executor: Executor | None = None,
            resume: bool = False, progress: Progress | None = None) -> Summary:
    """Collect ``config.episodes`` expert episodes into ``out``; returns the summary.

    Interrupting it (KeyboardInterrupt) keeps every completed shard; rerun with ``resume``.
    """
    if config.episodes < 1 or config.shard_size < 1:
        raise InputError("--episodes and --shard-size must be at least 1", file="<command line>")
    if config.render is not None and not config.ground:
        raise InputError("--render needs --ground", file="<command line>")
    out = Path(out)
    manifest = prepare_output(out, config, resume)
    executor = executor or SerialExecutor()
    done = set(manifest.completed)
    todo = [s for s in range(manifest.num_shards) if s not in done]
    total_eps = config.episodes
    eps_done = sum(len(manifest.shard_range(s)) for s in done)
    if progress:
        progress(eps_done, total_eps)
    start = time.perf_counter()
    new_eps = new_steps = 0
    cpu = 0.0
    for shard, result in executor.run(WorkerFactory(config), todo):
        cpu += result.cpu_seconds
        write_shard(out, shard, result.episodes, result.steps)
        manifest.completed.append(shard)
        manifest.totals[str(shard)] = [result.num_episodes, result.successes, result.num_steps]
        manifest.save(out)
        new_eps += result.num_episodes
        new_steps += result.num_steps
        eps_done += result.num_episodes
        if progress:
            progress(eps_done, total_eps)
    seconds = time.perf_counter() - start
    totals = [manifest.totals.get(str(s), [0, 0, 0]) for s in manifest.completed]
    return Summary(episodes=sum(t[0] for t in totals), successes=sum(t[1] for t in totals),
                   steps=sum(t[2] for t in totals), new_episodes=new_eps, seconds=seconds,
                   skipped_shards=len(done), new_steps=new_steps, cpu_seconds=cpu)


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("symplan")
    except Exception:  # noqa: BLE001 - not installed as a distribution
        return "unknown"
