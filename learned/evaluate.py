"""Roll a trained policy out in the household Gymnasium env and score it against the oracle.

Episodes run in lock-step batches: up to ``parallel`` envs are live at once and every decision
step is one batched forward pass, which is what makes evaluation fast on a CPU. An action the
world rejects (``info["action_valid"]`` false) is a failed step: it costs one of the 70 steps,
changes nothing, and is not added to the history the policy reads (the history says what the
agent *has done*). Decoding is greedy, except that the decision right after an infeasible step
is sampled from the policy's distribution, redrawn (up to ``REDRAWS`` times) while it is an
action the world already rejected since the last accepted one: the observation and history are
unchanged by a failure, so a greedy policy would repeat the rejected action until the step
limit, and a peaked distribution would mostly draw it again. Sampling uses one seeded generator
per evaluation, so an evaluation is deterministic.

Tasks: evaluation seed ``s``, episode ``e`` is task ``e`` of the split's stream with seed ``s``
(``env.sampler.task(split, e, s)``), the very task ``symplan collect-expert household --split
SPLIT --seed s`` writes as its episode ``e``. Every policy meets the same tasks.

Oracle lengths (for the oracle-weighted success) come from the env's ``info`` when it gives
them, else from the full-observability oracle planner on the episode's initial state; they are
only needed for successful episodes and are cached per task in a JSON file that several runs
can share (``oracle_cache``).
"""

from __future__ import annotations

import json
import time
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import torch

from learned.features import Featurizer, TextEncoder, collate, step_from_view
from learned.heads import NO_OBJECT
from learned.metrics import (
    SPLITS,
    EpisodeOutcome,
    load_outcomes,
    markdown_table,
    summarise,
    summary_to_json,
    write_outcomes,
)
from learned.policy import Policy, load_policy
from learned.templates import PastAction, class_of, parse_goal
from symplan.atomic import write_text_atomic
from symplan.errors import InputError

ACTION_LIMIT = 70
REDRAWS = 8  # draws per decision that avoid the actions rejected in the same state
EnvFactory = Callable[[str], object]  # split -> a Gymnasium env
Progress = Callable[[int, int], None]


def household_env_factory(limit: int = ACTION_LIMIT) -> EnvFactory:
    """The household env from ``symplan.envs`` (imported only when evaluation needs it).

    The envs one factory makes share one ``TaskSampler``: it holds the catalogue, goal pools
    and one ``HouseholdWorld`` per layout, all read-only during an episode (states are
    immutable values), so ``parallel`` envs load the data files once instead of each its own.
    """
    from symplan.envs import HouseholdEnv
    from symplan.world.tasks import TaskSampler

    shared: list[TaskSampler] = []

    def make(split: str):
        if not shared:
            shared.append(TaskSampler())
        return HouseholdEnv(split=split, max_steps=limit, sampler=shared[0])

    return make


def household_oracle(env) -> Callable[[], int]:
    """A deferred oracle-plan length for the episode ``env`` was just reset to."""
    from symplan.world.expert import oracle_plan

    base = env.unwrapped
    world, state, goal = base.world, base.state, base.goal

    def length() -> int:
        plan = oracle_plan(world, state, goal)
        return len(plan.plan) if plan.solved else -1

    return length


class OracleCache:
    """Oracle plan lengths by task, persisted as JSON (written atomically by ``save``)."""

    def __init__(self, path: str | Path | None = None) -> None:
        self.path = Path(path) if path is not None else None
        self.lengths: dict[str, int] = {}
        if self.path is not None and self.path.is_file():
            try:
                self.lengths = {k: int(v) for k, v in json.loads(self.path.read_text()).items()}
            except (json.JSONDecodeError, AttributeError, ValueError) as err:
                raise InputError(f"oracle cache is not a JSON object of lengths: {err}",
                                 str(self.path)) from None

    def get(self, key: str, compute: Callable[[], int]) -> int:
        if key not in self.lengths:
            self.lengths[key] = int(compute())
        return self.lengths[key]

    def save(self) -> None:
        if self.path is not None:
            write_text_atomic(self.path, json.dumps(self.lengths, indent=0, sort_keys=True) + "\n")


def _task_key(task) -> str:
    data = task.to_dict() if hasattr(task, "to_dict") else task
    return json.dumps(data, sort_keys=True, default=str)


def action_text(verb: str, objects: Sequence[str]) -> str:
    return "(" + " ".join([verb, *objects]) + ")"


@dataclass
class _Live:
    env: object
    seed: int
    episode: int
    goal: str
    view: dict
    info: dict
    oracle: Callable[[], int]
    task_key: str
    history: list[PastAction] = field(default_factory=list)
    steps: int = 0
    failed: int = 0
    agent_position: Sequence[float] | None = None
    last_failed: bool = False
    rejected: set[str] = field(default_factory=set)  # rejected since the last accepted action


def _chosen(decision, batch, vocab, row: int) -> tuple[int, list[str]]:
    """Row ``row`` of ``decision``: the verb index and the ids of its objects."""
    v = int(decision.verb[row])
    picks = [int(j) for j in decision.objects[row][: vocab.verb_arity[v]] if int(j) != NO_OBJECT]
    return v, [batch.node_ids[row][j] for j in picks]


def rollout(policy: Policy, tokenizer, make_env: EnvFactory, split: str, episodes: int,
            seeds: Sequence[int], limit: int = ACTION_LIMIT, parallel: int = 64,
            progress: Progress | None = None, oracle_cache: OracleCache | None = None,
            use_cache: bool = True) -> list[EpisodeOutcome]:
    """Run ``episodes`` episodes per seed of ``split``; outcomes in (seed, episode) order.

    ``use_cache``: let the policy reuse each episode's earlier work (``Policy.new_cache``; the
    decisions are the same up to float rounding); False runs every step from scratch.
    """
    policy.eval()
    featurizer = Featurizer(TextEncoder(tokenizer), policy.vocab, policy.features)
    vocab = policy.vocab
    cache = oracle_cache or OracleCache()
    todo = [(s, e) for s in seeds for e in range(episodes)]
    todo.reverse()
    n_total = len(todo)
    generator = torch.Generator().manual_seed(zlib.crc32(split.encode()) + 7919 * len(seeds))
    envs = [make_env(split) for _ in range(min(parallel, len(todo)))]
    slot = {id(env): i for i, env in enumerate(envs)}
    # A causal LID policy keeps each env's goal and history outputs between steps.
    prefixes = policy.new_cache() if use_cache else None
    done: list[EpisodeOutcome] = []

    def start(env) -> _Live:
        seed, episode = todo.pop()
        task = env.unwrapped.sampler.task(split, episode, seed)
        obs, info = env.reset(seed=seed, options={"task": task})
        given = info.get("oracle_plan_length")
        oracle = (lambda: given) if given is not None else household_oracle(env)
        return _Live(env, seed, episode, str(obs["goal"]), info["observation"], info, oracle,
                     _task_key(task), agent_position=obs.get("agent_position"))

    def finish(item: _Live) -> None:
        units = sum(p.count for p in parse_goal(item.goal))
        success = bool(item.info["success"])
        sat = units if success else int(round(float(item.info["goal_progress"]) * units))
        oracle = cache.get(item.task_key, item.oracle) if success else -1
        done.append(EpisodeOutcome(split, item.seed, item.episode, success, sat, units,
                                   item.steps, oracle, item.failed))
        if progress is not None:
            progress(len(done), n_total)

    live = [start(env) for env in envs]
    while live:
        steps = featurizer.encode_all([step_from_view(
            x.goal, x.view["nodes"], x.view["edges"], x.history, x.agent_position)
            for x in live])
        batch = collate(steps, len(vocab.states), vocab.max_arity)
        resample = torch.tensor([x.last_failed for x in live])
        with torch.no_grad():
            if prefixes is not None:
                decision = policy.act(batch, resample, generator, cache=prefixes,
                                      keys=[slot[id(x.env)] for x in live])
            else:
                decision = policy.act(batch, resample, generator)
        chosen = [_chosen(decision, batch, vocab, i) for i in range(len(live))]
        for _ in range(REDRAWS):
            again = [i for i, x in enumerate(live)
                     if x.rejected and action_text(vocab.verbs[chosen[i][0]], chosen[i][1])
                     in x.rejected]
            if not again:
                break
            rows = collate([steps[i] for i in again], len(vocab.states), vocab.max_arity)
            with torch.no_grad():
                redrawn = policy.act(rows, torch.ones(len(again), dtype=torch.bool), generator)
            for r, i in enumerate(again):
                chosen[i] = _chosen(redrawn, rows, vocab, r)
        still: list[_Live] = []
        for item, (v, ids) in zip(live, chosen, strict=True):
            text = action_text(vocab.verbs[v], ids)
            obs, _, terminated, truncated, info = item.env.step(text)
            item.steps += 1
            item.view, item.info = info["observation"], info
            item.agent_position = obs.get("agent_position")
            item.last_failed = not info.get("action_valid", True)
            if item.last_failed:
                item.failed += 1
                item.rejected.add(text)
            else:
                item.rejected.clear()
                item.history.append(PastAction(vocab.verbs[v], tuple(class_of(x) for x in ids)))
            if terminated or truncated or item.steps >= limit:
                finish(item)
                if todo:
                    still.append(start(item.env))
            else:
                still.append(item)
        live = still
    done.sort(key=lambda o: (o.seed, o.episode))
    return done


# -- the evaluate command's library side -------------------------------------------------------
@dataclass
class EvalResult:
    directory: Path
    outcomes: list[EpisodeOutcome]
    episodes_per_s: float


def policy_dir(run: str | Path) -> Path:
    """A run directory's trained policy, or the path itself if it is a policy directory."""
    run = Path(run)
    if (run / "policy.json").is_file():
        return run
    if (run / "policy" / "policy.json").is_file():
        return run / "policy"
    raise InputError(f"no trained policy in {run} (expected {run / 'policy' / 'policy.json'}; "
                     "did training finish?)", str(run))


def evaluate_run(run: str | Path, split: str, episodes: int, seeds: int,
                 make_env: EnvFactory | None = None, limit: int = ACTION_LIMIT,
                 parallel: int = 64, progress: Progress | None = None,
                 oracle_cache: str | Path | None = None, use_cache: bool = True) -> EvalResult:
    """Evaluate RUN's policy on one split and write ``RUN/eval/<split>/`` and the summary files.

    Writes ``episodes.jsonl`` and ``summary.json`` for the split, then regenerates
    ``RUN/eval/results.json``, ``results.md`` and ``splits.png`` from every split evaluated so
    far, and ``learning_curve.png`` from the run's log.
    """
    if split not in SPLITS:
        raise InputError(f"unknown split {split!r}; expected one of {', '.join(SPLITS)}",
                         "--split")
    if episodes < 1 or seeds < 1:
        raise InputError("--episodes and --seeds must be positive")
    run = Path(run)
    policy, tokenizer = load_policy(policy_dir(run))
    factory = make_env or household_env_factory(limit)
    out = (run if (run / "policy").is_dir() else run.parent) / "eval"
    cache = OracleCache(oracle_cache if oracle_cache is not None else out / "oracle_lengths.json")
    started = time.perf_counter()
    try:
        outcomes = rollout(policy, tokenizer, factory, split, episodes, list(range(seeds)),
                           limit, parallel, progress, cache, use_cache=use_cache)
    finally:
        cache.save()
    rate = len(outcomes) / max(1e-9, time.perf_counter() - started)
    write_outcomes(out / split / "episodes.jsonl", outcomes)
    summary = summarise(outcomes)
    write_text_atomic(out / split / "summary.json",
                json.dumps({"split": split, "episodes": episodes, "seeds": seeds,
                            "episodes_per_s": rate, **summary_to_json(summary)}, indent=2) + "\n")
    write_reports(out, run.name)
    return EvalResult(out, outcomes, rate)


def write_reports(eval_dir: Path, label: str) -> None:
    from learned.plots import learning_curves, split_bars

    summary = summarise(load_outcomes(eval_dir))
    ordered = {s: summary[s] for s in SPLITS if s in summary}
    write_text_atomic(eval_dir / "results.json",
                      json.dumps(summary_to_json(ordered), indent=2) + "\n")
    write_text_atomic(eval_dir / "results.md", markdown_table({label: ordered}))
    split_bars({label: ordered}, eval_dir / "splits.png")
    log = eval_dir.parent / "log.csv"
    if log.is_file():
        learning_curves({label: log}, eval_dir / "learning_curve.png")
