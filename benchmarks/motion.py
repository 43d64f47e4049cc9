"""Motion planning for grounded household plans: symplan (OMPL + FCL) against pybullet-planning.

    python benchmarks/motion.py [--scene 1] [--seed 0] [--queries 12] [--repeats 3]
                                [--time-limit 10] [--max-checks N] [--grounded 3]
                                [--no-peer] [--per-query]

One PyBullet world: scene N's kitchen with a normal placement of items and every kitchen door
open (the clutter a manipulator meets). From it, deterministic queries:

- base: the robot (arms tucked) drives between approach poses of two kitchen pieces;
- arm: the robot stands at a kitchen surface or open container, the right arm goes from its
  tuck to a pre-grasp pose of an item there (a goal found by IK and free of collision).

Each query is solved ``--repeats`` times by symplan's ``MotionPlanner`` (RRTConnect, FCL
checks, the checker built inside the timed region) and by pybullet-planning's RRT-Connect
(``plan_base_motion`` on a box the size of symplan's travel box, ``plan_joint_motion`` on the
same Panda body with the obstacles within reach and the same self-collision pairs), side by
side in this process. The table shows medians over queries of the per-query median time,
successes, and the ratio peer / symplan on queries both solved, in wall-clock and CPU time
(the CPU time of the process is what a loaded machine distorts least). Then validity checks
per second (random states) for both, and grounded trajectories per second: oracle plans of
sampled tasks carried out by ``execute_grounded``.

pybullet-planning keeps its PyBullet client id in a module constant (0), so the scene is built
in this process's first PyBullet connection. Its planners print nothing useful; stdout is kept
for the tables.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import itertools
import math
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import pybullet as pb
from pybullet_utils.bullet_client import BulletClient

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from symplan.geometry import transforms as tf  # noqa: E402
from symplan.geometry.executor import execute_grounded  # noqa: E402
from symplan.geometry.motion import (  # noqa: E402
    REACH,
    ArmChecker,
    BaseChecker,
    MotionConfig,
    MotionPath,
    MotionPlanner,
    arm_segment,
)
from symplan.geometry.primitives import PRE_GRASP, approach_poses, shifted, world_grasps  # noqa: E402
from symplan.geometry.robot import TUCK, MobileManipulator  # noqa: E402
from symplan.geometry.scene import build_scene  # noqa: E402
from symplan.world import HouseholdWorld, TaskSampler, load_scene  # noqa: E402


def kitchen_scene(index: int, seed: int):
    client = BulletClient(pb.DIRECT)
    if client._client != 0:
        raise SystemExit("pybullet-planning needs the scene in PyBullet client 0")
    scene = load_scene(index)
    world = HouseholdWorld(scene)
    state = world.initial_state(seed=seed, mode="normal")
    geo = build_scene(scene, state, client=client, rng=np.random.default_rng(seed))
    kitchen = [p.id for p in scene.furniture if p.room == "kitchen"]
    for fid in kitchen:
        if fid in geo.doors:
            geo.set_door(fid, geo.models[fid].leaves[0].open_angle)
    robot = MobileManipulator(client, rng=np.random.default_rng(0))
    return world, state, geo, robot, kitchen


def make_queries(geo, robot, kitchen, n: int, rng):
    for side in ("right", "left"):
        robot.set_arm(side, TUCK)
    stands = {}
    for fid in kitchen:
        poses = approach_poses(geo, robot, fid, rng, count=1)
        if poses:
            stands[fid] = poses[0]
    pairs = [p for p in itertools.permutations(sorted(stands), 2)]
    order = rng.permutation(len(pairs))
    base = [(stands[pairs[k][0]], stands[pairs[k][1]]) for k in order[:n]]
    arm = []
    items = [(i, geo.support_of(i)) for i in sorted(geo.item_poses)]
    holders = [f for f in stands if any(s and s[0] == f for _, s in items)]
    attempts = 0
    while holders and len(arm) < n and attempts < 10 * n:
        fid = holders[attempts % len(holders)]
        attempts += 1
        robot.set_base(*stands[fid])
        here = [(i, s) for i, s in items if s and s[0] == fid]
        item, (_, relation) = here[int(rng.integers(len(here)))]
        z = geo.item_poses[item][2, 3]
        robot.set_lift(float(np.clip(z - 0.6, 0.05, 0.75)))
        checker = ArmChecker(geo, robot, "right")
        for _grasp, world in world_grasps(geo, item, fid, relation)[:4]:
            goal = robot.arms["right"].ik(shifted(world, -PRE_GRASP - 0.1), rng, restarts=8)
            if goal is not None and checker.valid(goal):
                arm.append((stands[fid], robot.lift, goal))
                break
    return base, arm


# ------------------------------------------------------------------------------ symplan

def symplan_base(geo, robot, query, seed: int, config: MotionConfig):
    start, goal = query
    robot.set_base(*start)
    t0 = clock()
    result = MotionPlanner(config).plan_base(geo, robot, goal, np.random.default_rng(seed))
    return since(t0), isinstance(result, MotionPath), result.checks


def symplan_arm(geo, robot, query, seed: int, config: MotionConfig):
    base, lift, goal = query
    robot.set_base(*base)
    robot.set_lift(lift)
    robot.set_arm("right", TUCK)
    t0 = clock()
    result = MotionPlanner(config).plan_arm(geo, robot, "right", goal,
                                            np.random.default_rng(seed))
    return since(t0), isinstance(result, MotionPath), result.checks


# --------------------------------------------------------------------------------- peer

class Peer:
    """pybullet-planning's RRT-Connect on the same world (client 0)."""

    def __init__(self, geo, robot, config: MotionConfig, time_limit: float):
        import pybullet_planning as pp

        self.pp = pp
        self.geo = geo
        self.robot = robot
        self.config = config
        self.time_limit = time_limit
        ext, center = robot.travel_box()
        c = geo.client
        shape = c.createCollisionShape(pb.GEOM_BOX, halfExtents=(ext / 2).tolist(),
                                       collisionFramePosition=center.tolist())
        self.proxy = c.createMultiBody(0, shape, -1, basePosition=[0, 0, -10])
        robot_bodies = {robot.body, *(a.body for a in robot.arms.values())}
        self.scene_bodies = [b for name, b in geo.bodies.items() if name != "floor"
                             and (name not in geo.shapes or name in geo.in_world)]
        self.robot_bodies = robot_bodies
        arm = robot.arms["right"]
        links = [-1, *range(12)]
        wanted = set(robot.chain.self_pairs)
        self.disabled = {(a, b) for a in links for b in links if a < b
                         and (a, b) not in wanted and (b, a) not in wanted}
        self.arm_body = arm.body

    def _quiet(self):
        return contextlib.redirect_stdout(io.StringIO())

    def base(self, query, seed: int):
        """pybullet-planning's ``plan_base_motion``, rebuilt from its own parts: in 0.6.1 its
        collision function lacks the ``diagnosis`` argument its ``birrt`` passes."""
        from pybullet_planning.interfaces.planner_interface import SE2_pose_motion_planning as se2
        from pybullet_planning.motion_planners import birrt
        from pybullet_planning.utils import CIRCULAR_LIMITS

        start, goal = query
        c = self.geo.client
        (x0, y0), (x1, y1) = _bounds(self.geo)
        step = self.config.base_step
        resolutions = np.array([step, step, self.config.base_yaw_step])
        difference_fn = se2.get_base_difference_fn()
        distance_fn = se2.get_base_distance_fn(weights=np.ones(3))

        def sample_fn():
            return (np.random.uniform(x0, x1), np.random.uniform(y0, y1),
                    np.random.uniform(*CIRCULAR_LIMITS))

        def extend_fn(q1, q2):
            n = int(np.max(np.abs(np.divide(difference_fn(q2, q1), resolutions)))) + 1
            q = q1
            for i in range(n):
                q = tuple((1.0 / (n - i)) * np.array(difference_fn(q2, q)) + q)
                yield q

        def collision_fn(q, diagnosis=False):
            self.pp.set_base_values(self.proxy, q)
            return any(self.pp.pairwise_collision(self.proxy, b) for b in self.scene_bodies)

        np.random.seed(seed)
        # ``set_base_values`` keeps the body's height: put the proxy on the floor first (it
        # waits 10 m below it between queries), as symplan's travel box stands.
        c.resetBasePositionAndOrientation(self.proxy, [start[0], start[1], 0.0], [0, 0, 0, 1])
        t0 = clock()
        with self._quiet():
            self.pp.set_base_values(self.proxy, start)
            path = None
            if not collision_fn(start) and not collision_fn(goal):
                path = birrt(tuple(start), tuple(goal), distance_fn, sample_fn, extend_fn,
                             collision_fn, max_time=self.time_limit)
        elapsed = since(t0)
        c.resetBasePositionAndOrientation(self.proxy, [0, 0, -10], [0, 0, 0, 1])
        return elapsed, path is not None

    def arm(self, query, seed: int):
        base, lift, goal = query
        robot = self.robot
        robot.set_base(*base)
        robot.set_lift(lift)
        robot.set_arm("right", TUCK)
        shoulder = robot.arms["right"].mount[:3, 3]
        near = [b for b in self.scene_bodies if _aabb_near(self.geo.client, b, shoulder, REACH)]
        obstacles = near + [robot.body, robot.arms["left"].body]
        np.random.seed(seed)
        t0 = clock()
        with self._quiet():
            path = self.pp.plan_joint_motion(
                self.arm_body, list(range(7)), list(goal), obstacles=obstacles,
                self_collisions=True, disabled_collisions=self.disabled,
                resolutions=[self.config.arm_step] * 7, max_time=self.time_limit)
        return since(t0), path is not None

    def arm_collision_fn(self, query):
        base, lift, _goal = query
        self.robot.set_base(*base)
        self.robot.set_lift(lift)
        shoulder = self.robot.arms["right"].mount[:3, 3]
        near = [b for b in self.scene_bodies if _aabb_near(self.geo.client, b, shoulder, REACH)]
        return self.pp.get_collision_fn(
            self.arm_body, list(range(7)), obstacles=near + [self.robot.body,
                                                             self.robot.arms["left"].body],
            self_collisions=True, disabled_collisions=self.disabled)


def _aabb_near(client, body, point, radius) -> bool:
    lo, hi = (np.array(v) for v in client.getAABB(body))
    closest = np.clip(point, lo, hi)
    return float(np.linalg.norm(closest - point)) <= radius


def _bounds(geo):
    xs = [v for r in geo.scene.rooms for v in (r.min[0], r.max[0])]
    ys = [v for r in geo.scene.rooms for v in (r.min[1], r.max[1])]
    return (min(xs), min(ys)), (max(xs), max(ys))


# --------------------------------------------------------------------------------- runs

def clock() -> tuple[float, float]:
    return time.perf_counter(), time.process_time()


def since(start: tuple[float, float]) -> tuple[float, float]:
    """(wall, CPU) seconds since ``start``: CPU time is what a loaded machine distorts least."""
    return time.perf_counter() - start[0], time.process_time() - start[1]


def timed(fn, query, repeats: int):
    """Median wall and CPU seconds over ``repeats`` seeds, and whether every seed solved it."""
    runs = [fn(query, seed) for seed in range(repeats)]
    ok = all(r[1] for r in runs)
    return (statistics.median(r[0][0] for r in runs),
            statistics.median(r[0][1] for r in runs)), ok


def median_or_none(values):
    return statistics.median(values) if values else None


def fmt_ms(v) -> str:
    return "-" if v is None else f"{1000 * v:.1f}"


def checks_per_second(fn, states) -> float:
    t0 = time.perf_counter()
    for s in states:
        fn(s)
    return len(states) / (time.perf_counter() - t0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scene", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--queries", type=int, default=12)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--time-limit", type=float, default=10.0,
                    help="seconds per query (pybullet-planning's limit; symplan's safety net)")
    ap.add_argument("--max-checks", type=int, default=MotionConfig.max_checks,
                    help="symplan's budget of checked states per query (0: time limit only)")
    ap.add_argument("--grounded", type=int, default=3, help="oracle plans to ground")
    ap.add_argument("--no-peer", action="store_true")
    ap.add_argument("--per-query", action="store_true", help="also print each query's times")
    args = ap.parse_args(argv)
    load_start = os.getloadavg()[0]

    world, state, geo, robot, kitchen = kitchen_scene(args.scene, args.seed)
    import ompl.base  # noqa: F401  (imported here, not in the first timed query)
    import ompl.geometric  # noqa: F401
    import ompl.util  # noqa: F401
    rng = np.random.default_rng(args.seed)
    base_q, arm_q = make_queries(geo, robot, kitchen, args.queries, rng)
    # The box alone, as the peer plans it (a grounded retry's second, exact query is not
    # part of this comparison).
    config = MotionConfig(time_limit=args.time_limit, max_checks=args.max_checks or None,
                          exact_base=False)
    peer = None if args.no_peer else Peer(geo, robot, config, args.time_limit)

    rows, detail = [], []
    for kind, queries, ours, theirs in (
            ("base (SE(2))", base_q, lambda q, s: symplan_base(geo, robot, q, s, config),
             peer.base if peer else None),
            ("arm (7-DoF)", arm_q, lambda q, s: symplan_arm(geo, robot, q, s, config),
             peer.arm if peer else None)):
        mine, peer_t, both_ratio, mine_ok, peer_ok = [], [], [], 0, 0
        mine_cpu, peer_cpu, cpu_ratio = [], [], []
        for number, q in enumerate(queries):
            (t, cpu), ok = timed(ours, q, args.repeats)
            pt = pcpu = pok = None
            mine_ok += ok
            if ok:
                mine.append(t)
                mine_cpu.append(cpu)
            if theirs is not None:
                (pt, pcpu), pok = timed(theirs, q, args.repeats)
                peer_ok += pok
                if pok:
                    peer_t.append(pt)
                    peer_cpu.append(pcpu)
                if ok and pok:
                    both_ratio.append(pt / t)
                    cpu_ratio.append(pcpu / cpu)
            detail.append((kind, number, t, cpu, ok, pt, pcpu, pok))
        rows.append((kind, len(queries), mine_ok, median_or_none(mine), median_or_none(mine_cpu),
                     peer_ok, median_or_none(peer_t), median_or_none(peer_cpu),
                     median_or_none(both_ratio), median_or_none(cpu_ratio), len(both_ratio)))

    budget = f"{config.max_checks} checked states" if config.max_checks else "no check budget"
    load = f"{load_start:.1f} at the start, {os.getloadavg()[0]:.1f} at the end"
    print(f"## Motion planning, scene {args.scene} kitchen (seed {args.seed}), "
          f"{args.repeats} repeats per query, time limit {args.time_limit:g} s, symplan "
          f"{budget}; load average {load}\n")
    print("| query | n | symplan solved | symplan median ms (CPU) | pybullet-planning solved | "
          "pybullet-planning median ms (CPU) | ratio, wall (CPU), on queries both solved |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for kind, n, ok, med, cpu, pok, pmed, pcpu, ratio, cratio, both in rows:
        shown = "-" if ratio is None else f"{ratio:.1f}x ({cratio:.1f}x), {both} queries"
        print(f"| {kind} | {n} | {ok} | {fmt_ms(med)} ({fmt_ms(cpu)}) | "
              f"{pok if peer else '-'} | {fmt_ms(pmed)} ({fmt_ms(pcpu)}) | {shown} |")

    if args.per_query:
        print("\n| query | symplan ms (CPU) | solved | pybullet-planning ms (CPU) | solved |")
        print("| --- | --- | --- | --- | --- |")
        for kind, k, t, cpu, ok, pt, pcpu, pok in detail:
            print(f"| {kind} #{k} | {fmt_ms(t)} ({fmt_ms(cpu)}) | {ok} | {fmt_ms(pt)} "
                  f"({fmt_ms(pcpu)}) | {pok} |")

    # Validity checks per second on random states.
    lo, hi = _bounds(geo)
    base_states = rng.uniform([lo[0], lo[1], -math.pi], [hi[0], hi[1], math.pi], (2000, 3))
    robot.set_arm("right", TUCK)
    bc = BaseChecker(geo, robot)
    ours_base = checks_per_second(lambda s: bc.valid(*s), base_states)
    q0 = arm_q[0] if arm_q else ((robot.base[0], robot.base[1], robot.base[2]), robot.lift, TUCK)
    robot.set_base(*q0[0])
    robot.set_lift(q0[1])
    ac = ArmChecker(geo, robot, "right")
    arm_states = rng.uniform(robot.chain.lower, robot.chain.upper, (2000, 7))
    ours_arm = checks_per_second(ac.valid, arm_states)
    before = ac.checks
    elapsed = _timed_batch(ac, arm_states)
    ours_arm_batch = (ac.checks - before) / elapsed  # states actually checked
    print("\n| validity checks per second | symplan | pybullet-planning | ratio |")
    print("| --- | --- | --- | --- |")
    if peer is not None:
        fn = peer.arm_collision_fn(q0)
        theirs_arm = checks_per_second(fn, arm_states[:300])
        c = geo.client

        def peer_base(s):
            pos, quat = tf.to_pos_quat(tf.planar(*s))
            c.resetBasePositionAndOrientation(peer.proxy, pos, quat)
            return any(peer.pp.pairwise_collision(peer.proxy, b) for b in peer.scene_bodies)

        theirs_base = checks_per_second(peer_base, base_states[:300])
        c.resetBasePositionAndOrientation(peer.proxy, [0, 0, -10], [0, 0, 0, 1])
        print(f"| base, one state | {ours_base:,.0f} | {theirs_base:,.0f} | "
              f"{ours_base / theirs_base:.1f}x |")
        print(f"| arm, one state | {ours_arm:,.0f} | {theirs_arm:,.0f} | "
              f"{ours_arm / theirs_arm:.1f}x |")
        print(f"| arm, batched (a motion's states) | {ours_arm_batch:,.0f} | - | - |")
    else:
        print(f"| base, one state | {ours_base:,.0f} | - | - |")
        print(f"| arm, one state | {ours_arm:,.0f} | - | - |")
        print(f"| arm, batched (a motion's states) | {ours_arm_batch:,.0f} | - | - |")

    if args.grounded > 0:
        grounded(args)
    return 0


def _timed_batch(checker, states) -> float:
    """Time to check ``states`` as the motions of a path: consecutive states 0.02 rad apart
    (a batch stops at its first collision, so only checked states are counted)."""
    t0 = time.perf_counter()
    for k in range(0, len(states) - 1, 2):
        checker.valid_batch(arm_segment(states[k], states[k + 1], 0.02))
    return time.perf_counter() - t0


def grounded(args) -> None:
    """Oracle plans of sampled train tasks on the scene, carried out in fresh scenes."""
    from symplan.planners import get_planner
    from symplan.world.solve import household_problem

    sampler = TaskSampler()
    rng = np.random.default_rng(args.seed)
    plans = done = actions = 0
    t_total = 0.0
    for _ in range(args.grounded):
        task = sampler.sample("train", rng)
        task = dataclasses.replace(task, scene=args.scene)
        problem, world, state, _ = household_problem(task)
        result = get_planner("regression").solve(problem, time_limit=30.0)
        if not result.solved:
            continue
        plans += 1
        run = execute_grounded(world, state, result.plan, seed=task.seed)
        t_total += run.wall_time
        done += run.success
        actions += len(run.steps)
    print("\n| grounded execution | plans | carried out | actions | wall s | "
          "trajectories/s | actions/s |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    if plans:
        print(f"| oracle plans, train split, scene {args.scene} | {plans} | {done} | {actions} | "
              f"{t_total:.1f} | {plans / t_total:.3f} | {actions / t_total:.2f} |")


if __name__ == "__main__":
    raise SystemExit(main())
