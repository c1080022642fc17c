#!/usr/bin/env python3
"""Chains of Meta-World subtasks run by a served policy, as CALVIN's long-horizon protocol runs
them (docs/robot.md "Rollouts").

    MUJOCO_GL=egl PY scripts/robot/metaworld_eval.py eval --policy-json '["exo2egopose", "robot",
        "serve", "--run", "RUN"]' --out rollouts.json [--chains 20] [--seed 0] [--size 64]
        [--max-steps 150] [--record DIR] [--tasks drawer-open,...]

Chain c draws 5 distinct tasks of the suite (metaworld_suite.TASKS) from a generator seeded by
(--seed, c). Each subtask starts from a reset seeded apart from every training and validation
demonstration, sends the policy `reset` with the task's instruction, then one `step` per
simulator step (both 64 px cameras, CALVIN's robot_obs) for at most --max-steps steps, and is a
success as soon as the task's own success test holds. The chain stops at its first failure, as
CALVIN's. Meta-World has one task per scene, so unlike CALVIN each subtask starts in its own
freshly reset scene (docs/robot.md says what this changes).

Writes --out (atomically): the settings and, per chain, its tasks, the number completed and the
steps each subtask took. With --record DIR, each chain's static-camera frames are saved as
DIR/chain_%04d.npz (frames uint8 [T, H, W, 3], subtask int [T]).
"""

import argparse
import json
import os
import sys
import time
import warnings

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

from metaworld_suite import TASKS, Cameras, observation, to_metaworld  # noqa: E402
from protocol import PolicyProcess  # noqa: E402

CHAIN_LEN = 5
# Resets of evaluation subtasks: seeds far from those of the collected demonstrations.
EVAL_SEED_BASE = 1_500_000_000


def chain_tasks(seed, c, tasks):
    rng = np.random.default_rng([seed, c])
    return [tasks[i] for i in rng.choice(len(tasks), size=min(CHAIN_LEN, len(tasks)), replace=False)]


def run_subtask(env, cams, policy, max_steps, seed, frames):
    env._freeze_rand_vec = False
    env.seeded_rand_vec = True
    env.seed(seed)
    obs, _ = env.reset()
    last_grip = np.float32(1.0)
    for t in range(max_steps):
        static, gripper = cams.frame()
        if frames is not None:
            frames.append(static)
        robot_obs, _ = observation(env, obs, last_grip)
        h, w = static.shape[:2]
        images = {
            "rgb_static": (h, w, static.tobytes()),
            "rgb_gripper": (gripper.shape[0], gripper.shape[1], gripper.tobytes()),
        }
        action = policy.step(t, robot_obs, images)
        obs, _, _, _, info = env.step(to_metaworld(action))
        last_grip = np.float32(1.0 if action[6] > 0 else -1.0)
        if info["success"]:
            return True, t + 1
    return False, max_steps


def evaluate(args):
    warnings.filterwarnings("ignore", message="Constant\\(s\\) may be too high")
    from metaworld.env_dict import ALL_V3_ENVIRONMENTS_GOAL_OBSERVABLE as ENVS

    tasks = args.tasks.split(",") if args.tasks else list(TASKS)
    unknown = [t for t in tasks if t not in TASKS]
    if unknown:
        sys.exit(f"unknown task(s) {unknown}; the suite has {list(TASKS)}")
    policy = PolicyProcess(
        json.loads(args.policy_json),
        "metaworld",
        7,
        15,
        {"rgb_static": (args.size, args.size), "rgb_gripper": (args.size, args.size)},
    )
    envs = {}
    chains = []
    t0 = time.time()
    try:
        for c in range(args.chains):
            names = chain_tasks(args.seed, c, tasks)
            frames, subtask = ([] if args.record else None), []
            done, steps = 0, []
            for i, task in enumerate(names):
                if task not in envs:
                    env = ENVS[f"{task}-v3-goal-observable"](seed=args.seed)
                    envs[task] = (env, Cameras(env, args.size))
                env, cams = envs[task]
                _, task_name, templates = TASKS[task]
                policy.reset(templates[(c + i) % len(templates)], task_name)
                before = len(frames) if frames is not None else 0
                seed = (EVAL_SEED_BASE + (args.seed * 100_003 + c) * CHAIN_LEN + i) % (2**31)
                ok, n = run_subtask(env, cams, policy, args.max_steps, seed, frames)
                if frames is not None:
                    subtask.extend([i] * (len(frames) - before))
                steps.append(n)
                if not ok:
                    break
                done += 1
            chains.append({"tasks": [TASKS[t][1] for t in names], "completed": done, "steps": steps})
            print(f"chain {c + 1}/{args.chains}: {done}/{len(names)} ({', '.join(TASKS[t][1] for t in names[: done + 1])})",
                  file=sys.stderr, flush=True)
            if args.record:
                os.makedirs(args.record, exist_ok=True)
                path = os.path.join(args.record, f"chain_{c:04d}.npz")
                tmp = path + f".tmp-{os.getpid()}.npz"
                np.savez_compressed(tmp, frames=np.stack(frames), subtask=np.array(subtask, np.int32))
                os.replace(tmp, path)
    finally:
        code = policy.close()
        for env, cams in envs.values():
            cams.renderer.close()
    result = {
        "suite": "metaworld",
        "policy": policy.name,
        "seed": args.seed,
        "size": args.size,
        "max_steps": args.max_steps,
        "tasks": [TASKS[t][1] for t in tasks],
        "seconds": round(time.time() - t0, 1),
        "policy_exit": code,
        "chains": chains,
    }
    tmp = args.out + f".tmp-{os.getpid()}"
    with open(tmp, "w") as f:
        json.dump(result, f, indent=1)
    os.replace(tmp, args.out)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    e = sub.add_parser("eval", help="run chains of subtasks with a served policy")
    e.add_argument("--policy-json", required=True, help="the policy's command line as a JSON list")
    e.add_argument("--out", required=True)
    e.add_argument("--chains", type=int, default=20)
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--size", type=int, default=64)
    e.add_argument("--max-steps", type=int, default=150)
    e.add_argument("--record", default="")
    e.add_argument("--tasks", default="")
    args = p.parse_args()
    evaluate(args)


if __name__ == "__main__":
    main()
