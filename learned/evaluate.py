"""Roll a trained policy out in the household Gymnasium env and score it against the oracle.

Episodes run in lock-step batches: up to ``parallel`` envs are live at once and every decision
step is one batched forward pass, which is what makes evaluation fast on a CPU (and
``workers`` processes run such batches side by side, ``learned/rollout_workers.py``). An action the
world rejects (``info["action_valid"]`` false) is a failed step: it costs one of the 70 steps,
changes nothing, and is not added to the history the policy reads (the history says what the
agent *has done*). Decoding is greedy, except that the decision right after an infeasible step
is sampled from the policy's distribution, redrawn (up to ``REDRAWS`` times) while it is an
action the world already rejected since the last accepted one: the observation and history are
unchanged by a failure, so a greedy policy would repeat the rejected action until the step
limit, and a peaked distribution would mostly draw it again. Sampling uses one seeded stream
per episode (``episode_rng``), so an evaluation is deterministic and its outcomes do not depend
on which episodes share a batch or a process. A refused action changes nothing the policy reads,
so the next decision reuses the step's encoding and runs only the heads again. An env with
``advance`` (the household's) is stepped through it and its world ``Observation`` read
directly (``step_from_observation``): the same transitions and inputs as ``step`` and its
observation dicts (tested), without building the Gymnasium observation and info that the
policy never reads.

Tasks: evaluation seed ``s``, episode ``e`` is task ``e`` of the split's stream with seed ``s``
(``env.sampler.task(split, e, s)``), the very task ``symplan collect-expert household --split
SPLIT --seed s`` writes as its episode ``e``. Every policy meets the same tasks.

Oracle lengths (for the oracle-weighted success) come from the env's ``info`` when it gives
them, else from the full-observability oracle planner on the episode's initial state; they are
only needed for successful episodes and are cached per task in a JSON file that several runs
can share (``oracle_cache``).
"""

from __future__ import annotations

import contextlib
import gc
import json
import time
import zlib
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch.nn.utils.rnn import pad_sequence

from learned.data import collector_paused
from learned.features import (
    Featurizer,
    StepInput,
    TextEncoder,
    collate,
    step_from_observation,
    step_from_view,
)
from learned.heads import NO_OBJECT
from learned.metrics import (
    EVAL_SPLITS,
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
REDRAWS = 8  # draws per decision that avoid the actions rejected in the same state (made
# together, in one pass of the heads; the first one not rejected yet is taken)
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


def household_oracle(env, contexts: dict | None = None) -> Callable[[], int]:
    """A deferred oracle-plan length for the episode ``env`` was just reset to.

    ``contexts``: planning contexts by layout, kept by the caller across episodes. A context
    grounds its layout once (about 0.3 s here), which would otherwise be paid again for every
    successful episode; ``symplan collect-expert`` keeps them the same way.
    """
    from symplan.world.expert import ExpertConfig, oracle_plan

    base = env.unwrapped
    world, state, goal = base.world, base.state, base.goal

    def length() -> int:
        context = None
        if contexts is not None:
            if id(world) not in contexts:  # the world is kept too, so its id stays its own
                contexts[id(world)] = (world, ExpertConfig().context(world))
            context = contexts[id(world)][1]
        plan = oracle_plan(world, state, goal, context=context)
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


SAMPLING_STREAM = 3  # an episode's draws: default_rng([seed, crc32(split), episode, 3])


def episode_rng(split: str, seed: int, episode: int) -> np.random.Generator:
    """The random stream of one evaluation episode's sampled decisions.

    Per episode, not per evaluation, so that what an episode draws depends on nothing but its
    own decisions: the results are the same whichever episodes share a batch (``parallel``)
    or a process (``workers``)."""
    return np.random.default_rng([seed, zlib.crc32(split.encode()), episode, SAMPLING_STREAM])


@dataclass
class _Live:
    env: object
    seed: int
    episode: int
    goal: str
    view: object  # the observation dict of ``info``, or the world's Observation (``lean``)
    info: dict | None  # the last step's info (None: ``lean``, read off the env)
    oracle: Callable[[], int]
    task_key: str
    rng: np.random.Generator
    history: list[PastAction] = field(default_factory=list)
    steps: int = 0
    failed: int = 0
    agent_position: Sequence[float] | None = None
    last_failed: bool = False
    rejected: set[str] = field(default_factory=set)  # rejected since the last accepted action
    # What the policy computed for the current (goal, history, observation), kept while a
    # refused action leaves all three unchanged: context [W], node outputs [n, W'], node ids.
    context: torch.Tensor | None = None
    nodes: torch.Tensor | None = None
    node_ids: list[str] = field(default_factory=list)
    lean: bool = False  # stepped through ``env.advance`` (see ``_roll``)

    @property
    def key(self) -> tuple[int, int]:
        return (self.seed, self.episode)

    def step_input(self, nodes: dict) -> StepInput:
        if self.lean:
            return step_from_observation(self.goal, self.view, self.history, self.agent_position,
                                         nodes)
        return step_from_view(self.goal, self.view["nodes"], self.view["edges"], self.history,
                              self.agent_position)

    def act(self, action: str) -> tuple[bool, bool]:
        """Step the env: (whether the world accepted the action, whether the episode ended)."""
        env = self.env
        if self.lean:
            valid, terminated, truncated = env.advance(action)
            if valid:
                self.view, self.agent_position = env.observation, env.agent_position
        else:
            obs, _, terminated, truncated, info = env.step(action)
            self.view, self.info = info["observation"], info
            self.agent_position = obs.get("agent_position")
            valid = info.get("action_valid", True)
        return valid, terminated or truncated

    def result(self) -> tuple[bool, float]:
        """(success, goal progress) after the last step."""
        if self.lean:
            return bool(self.env.success), float(self.env.progress)
        return bool(self.info["success"]), float(self.info["goal_progress"])


def _lean(env) -> bool:
    """Whether the env offers ``advance`` (``symplan.envs.HouseholdEnv``): ``step``'s
    transition without building its Gymnasium observation and info, which the policy does not
    read (it reads the world's ``Observation``, ``env.observation``) and which cost two thirds
    as much as the world's own work of a step. Such an env is stepped through it: the same
    episodes (tested)."""
    return callable(getattr(env, "advance", None)) and hasattr(env, "observation")


def _encode(policy: Policy, batch, prefixes, keys: list) -> tuple[torch.Tensor, torch.Tensor]:
    """``Policy.act``'s encoding half: the context and node outputs of each row."""
    if prefixes is not None:
        return policy.encode_cached(batch, prefixes, keys)
    return policy.encode(batch)


def _stacked(live: Sequence[_Live]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The rows' kept encodings as a padded batch: context, nodes, node mask."""
    counts = torch.tensor([x.nodes.shape[0] for x in live])
    nodes = pad_sequence([x.nodes for x in live], batch_first=True)
    if nodes.shape[1] == 0:  # no row sees a node: keep one (masked) slot, as collate does
        nodes = nodes.new_zeros((len(live), 1, nodes.shape[-1]))
    mask = torch.arange(nodes.shape[1]) < counts.unsqueeze(1)
    return torch.stack([x.context for x in live]), nodes, mask


def _draws(rows: Sequence[_Live], sample: Sequence[bool], slots: int) -> torch.Tensor:
    """Uniforms for the sampled rows, each from its own episode's stream (zeros elsewhere)."""
    out = np.zeros((len(rows), slots))
    for i, (x, s) in enumerate(zip(rows, sample, strict=True)):
        if s:
            out[i] = x.rng.random(slots)
    return torch.from_numpy(out)


@contextlib.contextmanager
def heap_frozen() -> Iterator[None]:
    """Every object alive now left out of the cycle collector's traversals until the block
    ends (``gc.freeze``), unless something froze objects already (then nothing changes).

    A lock step runs with the collector paused (``collector_paused``) and the collection that
    follows traverses what survived it, and now and then everything the process holds: the
    model, the tokenizer, the layouts' worlds. None of that becomes garbage during a rollout;
    frozen, it costs the collections nothing (collections took about 4% of a trained
    policy's rollout, a third of that once frozen). Collecting is otherwise unchanged, so what
    the rollout computes is too."""
    if gc.get_freeze_count():
        yield
        return
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


Tasks = Iterator[tuple[int, int]]  # (seed, episode) pairs still to run
Emit = Callable[[EpisodeOutcome, str, int], None]  # (outcome, task key, oracle length)


def _roll(policy: Policy, tokenizer, make_env: EnvFactory, split: str, tasks: Tasks,
          limit: int, parallel: int, use_cache: bool, oracle_lengths: dict[str, int],
          emit: Emit, reuse: bool = True) -> None:
    """Run the episodes ``tasks`` yields, ``parallel`` at a time in lock step; ``emit`` each.

    A step computes the policy's encoding only for the episodes whose state changed: after a
    refused action the goal, history and observation are those of the step before (the world
    did not move, the history records accepted actions only), so the kept encoding is reused
    and only the heads run again. The decisions are those of recomputing (tested).
    """
    policy.eval()
    featurizer = Featurizer(TextEncoder(tokenizer), policy.vocab, policy.features)
    vocab, heads = policy.vocab, policy.heads
    slots = 1 + vocab.max_arity
    # A causal LID policy keeps each episode's goal and history outputs between steps.
    prefixes = policy.new_cache() if use_cache else None
    planning: dict = {}  # the oracle's planning context per layout
    node_cache: dict = {}  # the policy's view of each world node seen (``step_from_observation``)

    def start(env) -> _Live | None:
        seed_episode = next(tasks, None)
        if seed_episode is None:
            return None
        seed, episode = seed_episode
        task = env.unwrapped.sampler.task(split, episode, seed)
        obs, info = env.reset(seed=seed, options={"task": task})
        given = info.get("oracle_plan_length")
        oracle = (lambda: given) if given is not None else household_oracle(env, planning)
        lean = _lean(env)
        return _Live(env, seed, episode, str(obs["goal"]),
                     env.observation if lean else info["observation"], None if lean else info,
                     oracle, _task_key(task), episode_rng(split, seed, episode),
                     agent_position=obs.get("agent_position"), lean=lean)

    def finish(item: _Live) -> None:
        units = sum(p.count for p in parse_goal(item.goal))
        success, progress = item.result()
        sat = units if success else int(round(progress * units))
        oracle = -1
        if success:
            if item.task_key not in oracle_lengths:
                oracle_lengths[item.task_key] = int(item.oracle())
            oracle = oracle_lengths[item.task_key]
        if prefixes is not None:
            prefixes.clear(item.key)
        emit(EpisodeOutcome(split, item.seed, item.episode, success, sat, units, item.steps,
                            oracle, item.failed), item.task_key, oracle)

    live = []
    for _ in range(parallel):
        item = start(make_env(split))
        if item is None:
            break
        live.append(item)
    while live:
        # One lock step makes thousands of short-lived objects (observations, features).
        with collector_paused():
            changed = [x for x in live if x.context is None]
            if changed:
                steps = featurizer.encode_all([x.step_input(node_cache) for x in changed])
                batch = collate(steps, len(vocab.states), vocab.max_arity)
                with torch.no_grad():
                    context, nodes = _encode(policy, batch, prefixes, [x.key for x in changed])
                for r, x in enumerate(changed):  # copies: a view would keep the whole batch alive
                    x.context, x.node_ids = context[r].clone(), batch.node_ids[r]
                    x.nodes = nodes[r, :len(x.node_ids)].clone()
            context, nodes, mask = _stacked(live)
            sample = [x.last_failed for x in live]
            with torch.no_grad():
                decision = heads.decode(context, nodes, mask, torch.tensor(sample),
                                        draws=_draws(live, sample, slots))
            chosen = _actions(decision, vocab, [x.node_ids for x in live])
            again = [i for i, x in enumerate(live)
                     if x.rejected and action_text(vocab.verbs[chosen[i][0]], chosen[i][1])
                     in x.rejected]
            if again:  # all REDRAWS draws of each such row in one pass; the first new one wins
                rows = [i for i in again for _ in range(REDRAWS)]
                draws = np.concatenate([live[i].rng.random((REDRAWS, slots)) for i in again])
                with torch.no_grad():
                    redrawn = heads.decode(context[rows], nodes[rows], mask[rows],
                                           torch.ones(len(rows), dtype=torch.bool),
                                           draws=torch.from_numpy(draws))
                options = _actions(redrawn, vocab, [live[i].node_ids for i in rows])
                for k, i in enumerate(again):
                    mine = options[k * REDRAWS:(k + 1) * REDRAWS]
                    chosen[i] = next((a for a in mine if action_text(vocab.verbs[a[0]], a[1])
                                      not in live[i].rejected), mine[-1])
            still: list[_Live] = []
            for item, (v, ids) in zip(live, chosen, strict=True):
                text = action_text(vocab.verbs[v], ids)
                valid, ended = item.act(text)
                item.steps += 1
                item.last_failed = not valid
                if item.last_failed:
                    item.failed += 1
                    item.rejected.add(text)
                else:
                    item.rejected.clear()
                    item.history.append(PastAction(vocab.verbs[v], tuple(class_of(x) for x in ids)))
                    item.context = item.nodes = None  # the state moved: encode it afresh
                if not reuse:
                    item.context = item.nodes = None
                if ended or item.steps >= limit:
                    finish(item)
                    item = start(item.env)
                if item is not None:
                    still.append(item)
            live = still


def _actions(decision, vocab, node_ids: Sequence[Sequence[str]]) -> list[tuple[int, list[str]]]:
    """Each row's decision: the verb index and the ids of its objects."""
    actions = []
    for v, objects, ids in zip(decision.verb.tolist(), decision.objects.tolist(), node_ids,
                               strict=True):
        actions.append((v, [ids[j] for j in objects[: vocab.verb_arity[v]] if j != NO_OBJECT]))
    return actions


def rollout(policy: Policy, tokenizer, make_env: EnvFactory, split: str, episodes: int,
            seeds: Sequence[int], limit: int = ACTION_LIMIT, parallel: int = 64,
            progress: Progress | None = None, oracle_cache: OracleCache | None = None,
            use_cache: bool = True, workers: int = 1, reuse: bool = True
            ) -> list[EpisodeOutcome]:
    """Run ``episodes`` episodes per seed of ``split``; outcomes in (seed, episode) order.

    ``use_cache``: let the policy reuse each episode's earlier work (``Policy.new_cache``; the
    decisions are the same up to float rounding); False runs every step from scratch.
    ``reuse``: keep an episode's encoding across a refused action (False encodes every step
    afresh; the decisions are the same, tested).
    ``workers``: processes rolling out disjoint episodes, one torch thread each (forked, so
    the policy and env factory are inherited, not pickled; Linux/macOS). Every episode draws
    from its own stream (``episode_rng``), so the outcomes do not depend on ``workers`` or
    ``parallel``.
    """
    cache = oracle_cache or OracleCache()
    todo = [(s, e) for s in seeds for e in range(episodes)]
    done: list[EpisodeOutcome] = []

    def emit(outcome: EpisodeOutcome, key: str, length: int) -> None:
        if outcome.success:
            cache.lengths.setdefault(key, length)
        done.append(outcome)
        if progress is not None:
            progress(len(done), len(todo))

    workers = max(1, min(workers, len(todo)))
    if workers == 1:
        with heap_frozen():
            _roll(policy, tokenizer, make_env, split, iter(todo), limit, parallel, use_cache,
                  cache.lengths, emit, reuse)
    else:
        from learned.rollout_workers import run_workers

        share = min(parallel, -(-len(todo) // workers))
        prepare = getattr(make_env(split).unwrapped.sampler, "prepare", None)
        if prepare is not None:
            prepare(split)  # load the layouts once, before the workers fork

        def work(tasks: Tasks, send: Emit) -> None:
            _roll(policy, tokenizer, make_env, split, tasks, limit, share, use_cache,
                  dict(cache.lengths), send, reuse)

        with heap_frozen():  # before the fork: the workers inherit the frozen heap
            run_workers(work, todo, workers, emit)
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
                 oracle_cache: str | Path | None = None, use_cache: bool = True,
                 workers: int = 1) -> EvalResult:
    """Evaluate RUN's policy on one split and write ``RUN/eval/<split>/`` and the summary files.

    Writes ``episodes.jsonl`` and ``summary.json`` for the split, then regenerates
    ``RUN/eval/results.json``, ``results.md`` and ``splits.png`` from every split evaluated so
    far, and ``learning_curve.png`` from the run's log.
    """
    if split not in EVAL_SPLITS:
        raise InputError(f"unknown split {split!r}; expected one of {', '.join(EVAL_SPLITS)}",
                         "--split")
    if episodes < 1 or seeds < 1:
        raise InputError("--episodes and --seeds must be positive")
    if workers < 1 or parallel < 1:
        raise InputError("--workers and --parallel must be positive")
    run = Path(run)
    policy, tokenizer = load_policy(policy_dir(run))
    factory = make_env or household_env_factory(limit)
    out = (run if (run / "policy").is_dir() else run.parent) / "eval"
    cache = OracleCache(oracle_cache if oracle_cache is not None else out / "oracle_lengths.json")
    started = time.perf_counter()
    try:
        outcomes = rollout(policy, tokenizer, factory, split, episodes, list(range(seeds)),
                           limit, parallel, progress, cache, use_cache=use_cache,
                           workers=workers)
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
    ordered = {s: summary[s] for s in EVAL_SPLITS if s in summary}
    write_text_atomic(eval_dir / "results.json",
                      json.dumps(summary_to_json(ordered), indent=2) + "\n")
    write_text_atomic(eval_dir / "results.md", markdown_table({label: ordered}))
    split_bars({label: ordered}, eval_dir / "splits.png")
    log = eval_dir.parent / "log.csv"
    if log.is_file():
        learning_curves({label: log}, eval_dir / "learning_curve.png")
