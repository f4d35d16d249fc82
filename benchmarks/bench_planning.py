"""Cost of one free-space segment: sample a pose of the IK class, solve its IK, plan, time.

For each default IK class: a chain of random segments as fsds runs them (each goal becomes
the next start), timed end to end: PoseSampler.sample (random pose, analytic IK on the
class branch, singularity and collision checks), JointPlanner.plan (direct segment check,
RRTConnect when it is blocked) and time_parametrize (Ruckig, sampled at 10 ms). A fourth
case plans around a wall so that every segment needs RRTConnect.

    python benchmarks/bench_planning.py [--segments 200]
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from ftcollect.planners import (ArmIK, CollisionChecker, JointLimits, JointPlanner, PoseSampler,
                                load_ik_classes, time_parametrize)
from ftcollect.robots import Plate, RobotModel, SceneConfig

from results import Report


SIM_SPEED = 160.0   # the simulator's free-motion real-time factor (bench_sim.py)


def main() -> None:
    report = Report("bench_planning")
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--segments", type=int, default=200)
    args = ap.parse_args()
    classes = load_ik_classes()
    report.print(f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}")
    for cid, c in classes.items():
        model = RobotModel.load(c.scene("sphere50"))
        checker = CollisionChecker(model)
        sampler = PoseSampler(c, classes, model, seed=cid, checker=checker)
        planner = JointPlanner(checker)
        limits = JointLimits.low_speed(model.params)
        q = sampler.sample().q
        costs, motion, ompl = [], [], 0
        for k in range(args.segments):
            begin = time.perf_counter()
            goal = sampler.sample().q
            path = planner.plan(q, goal, seed=k)
            traj = time_parametrize(path.waypoints, limits, 0.01)
            costs.append(time.perf_counter() - begin)
            motion.append(traj.duration)
            ompl += len(path.waypoints) > 2
            q = goal
        c_ms = np.array(costs) * 1e3
        real = np.sum(costs) / np.sum(motion)
        sim = np.sum(costs) / (np.sum(costs) + np.sum(motion) / SIM_SPEED)
        report.print(f"class {cid} ({c.name:12s}) segment: median {np.median(c_ms):5.2f} ms, p95 "
                     f"{np.percentile(c_ms, 95):5.2f} ms, max {c_ms.max():5.1f} ms; motion median "
                     f"{np.median(motion):.2f} s; planning = {100 * real:.2f} % of a real-time run, "
                     f"{100 * sim:.0f} % of a {SIM_SPEED:g}x simulated one; "
                     f"{ompl}/{args.segments} needed RRTConnect")

    wall = Plate(pos=(0.35, 0.12, 0.15), rpy_deg=(-90, 0, 0), size_xy=(0.5, 0.3))
    model = RobotModel.load(SceneConfig(tool="sphere50", plate=wall))
    ik = ArmIK(model)
    down = np.diag([1.0, -1.0, -1.0])
    a = ik.solve(down, np.array([0.40, 0.0, 0.08]), seed=model.home()).q
    b = ik.solve(down, np.array([0.40, 0.25, 0.08]), seed=model.home()).q
    planner = JointPlanner(CollisionChecker(model))
    limits = JointLimits.low_speed(model.params)
    costs = []
    for k in range(min(args.segments, 50)):
        begin = time.perf_counter()
        time_parametrize(planner.plan(a, b, seed=k).waypoints, limits, 0.01)
        costs.append(time.perf_counter() - begin)
    c_ms = np.array(costs) * 1e3
    report.print(f"around a wall (RRTConnect every time): median {np.median(c_ms):5.1f} ms, p95 "
                 f"{np.percentile(c_ms, 95):5.1f} ms")
    report.save()


if __name__ == "__main__":
    main()
