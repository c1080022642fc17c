#!/usr/bin/env python3
"""The no-download robot suite: Meta-World's scripted experts recorded in CALVIN's format.

    python3 -m venv .venv-robot && .venv-robot/bin/pip install -r scripts/robot/requirements.txt
    MUJOCO_GL=egl .venv-robot/bin/python scripts/robot/metaworld_suite.py collect --out DIR \\
        [--demos 10] [--val-demos 2] [--seed 0] [--size 64] [--tasks drawer-open,push,...]

For every task of the suite (TASKS below) and every demonstration, the bundled scripted expert
(`metaworld.policies`) runs in the goal-observable environment from a reset seeded by
(--seed, task, demo) until the task's own success test holds (at most MAX_STEPS steps; a demo that
does not succeed is not kept, and the summary counts it). Each step is written as one frame of
CALVIN's layout (docs/robot.md), numbered by a global frame id:

    DIR/{training,validation}/episode_%07d.npz   rgb_static (size, size, 3): the `corner` camera,
        flipped upright; rgb_gripper (size, size, 3): `gripperPOV`; actions (7): absolute TCP
        position (3, m), Euler angles (3, zeros: Meta-World's hand does not rotate), gripper
        (+1 open, -1 closed); rel_actions (7): the expert's action as Meta-World applies it,
        position deltas in [-1, 1] (x 1/100 m), zeros for rotation, gripper; robot_obs (15): TCP
        position, Euler angles (zeros), gripper opening, the 7 arm joints, gripper action;
        scene_obs (24): the 14 object values of Meta-World's observation, the goal (3), zeros
    DIR/{split}/ep_start_end_ids.npy, ep_lens.npy, statistics.yaml,
        lang_annotations/auto_lang_ann.npy (pickled, as CALVIN's) and the files of
        scripts/calvin_to_json.py (auto_lang_ann.json, statistics.json)

Every demo is one recording and one language annotation (its templated instruction over all its
frames). Frame ids are fixed by (split, task, demo): demo d of task k has ids from
((k * 1000 + d) * FRAMES_PER_DEMO), so a rerun writes the same files, and a demo whose marker
`.done/<task>-<demo>` exists is not recorded again (resumable). Files are written to temporary
names and renamed.
"""

import argparse
import json
import os
import subprocess
import sys
import warnings

import numpy as np

MAX_STEPS = 300
FRAMES_PER_DEMO = 1000  # ids reserved per demo (> MAX_STEPS)

# Meta-World task → (expert policy class, CALVIN-style task name, instruction templates).
TASKS = {
    "drawer-open": ("SawyerDrawerOpenV3Policy", "open_drawer", ["pull the drawer open", "open the drawer"]),
    "button-press-topdown": (
        "SawyerButtonPressTopdownV3Policy",
        "press_button",
        ["press the button from the top", "push the button down"],
    ),
    "window-open": ("SawyerWindowOpenV3Policy", "open_window", ["slide the window open", "open the window"]),
    "door-open": ("SawyerDoorOpenV3Policy", "open_door", ["pull the door open", "open the door"]),
    "reach": ("SawyerReachV3Policy", "reach_goal", ["move the gripper to the goal", "reach the target point"]),
    "push": ("SawyerPushV3Policy", "push_puck", ["push the puck to the goal", "slide the puck to the target"]),
    "pick-place": (
        "SawyerPickPlaceV3Policy",
        "pick_place_puck",
        ["pick up the puck and place it at the goal", "move the puck to the target"],
    ),
}


def save_atomic_npz(path, **arrays):
    tmp = path + f".tmp-{os.getpid()}.npz"
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, path)


def save_atomic_npy(path, value, allow_pickle=False):
    tmp = path + f".tmp-{os.getpid()}.npy"
    np.save(tmp, value, allow_pickle=allow_pickle)
    os.replace(tmp, path)


class Cameras:
    def __init__(self, env, size):
        import mujoco

        self.renderer = mujoco.Renderer(env.model, size, size)
        # Shadows, reflections and anti-aliasing off: about 10x faster than env.render().
        for flag in ("mjRND_SHADOW", "mjRND_REFLECTION", "mjRND_SKYBOX"):
            self.renderer.scene.flags[getattr(mujoco.mjtRndFlag, flag)] = 0
        self.env = env

    def grab(self, camera):
        self.renderer.update_scene(self.env.data, camera=camera)
        return self.renderer.render().copy()

    def frame(self):
        # The corner cameras render upside down.
        return self.grab("corner")[::-1].copy(), self.grab("gripperPOV")


def record_demo(env, policy, cams, seed):
    """One expert demonstration: per-step arrays, or None if the task did not succeed."""
    # Meta-World's reset ignores its seed argument; its own seeding draws the object and goal
    # positions from the environment's generator.
    env._freeze_rand_vec = False
    env.seeded_rand_vec = True
    env.seed(seed)
    obs, _ = env.reset()
    frames = []
    last_grip = np.float32(1.0)  # the hand starts open
    for _ in range(MAX_STEPS):
        action = np.clip(policy.get_action(obs), -1.0, 1.0).astype(np.float32)
        static, gripper = cams.frame()
        grip = np.float32(1.0 if action[3] <= 0 else -1.0)
        robot_obs, scene_obs = observation(env, obs, last_grip)
        tcp = robot_obs[:3]
        frames.append(
            {
                "rgb_static": static,
                "rgb_gripper": gripper,
                "actions": np.array([*tcp, 0, 0, 0, grip], np.float32),
                "rel_actions": np.array([*action[:3], 0, 0, 0, grip], np.float32),
                "robot_obs": robot_obs,
                "scene_obs": scene_obs,
            }
        )
        obs, _, _, _, info = env.step(action)
        last_grip = grip
        if info["success"]:
            return frames
    return None


def observation(env, obs, last_grip):
    """CALVIN's robot_obs (15) and scene_obs (24) of the current state. robot_obs[14] is the
    gripper action last executed (+1 open, -1 closed), as CALVIN's: the state before this step's
    action, never the action itself."""
    robot_obs = np.zeros(15, np.float32)
    robot_obs[:3] = np.asarray(env.tcp_center, np.float32)
    robot_obs[6] = obs[3]
    robot_obs[7:14] = env.data.qpos[:7]
    robot_obs[14] = last_grip
    scene_obs = np.zeros(24, np.float32)
    scene_obs[:14] = obs[4:18]
    scene_obs[14:17] = obs[-3:]
    return robot_obs, scene_obs


def to_metaworld(action):
    """A CALVIN-format action (7: relative position, rotation, gripper +1 open / -1 closed) as
    Meta-World's (4: position deltas, grip effort > 0 closes)."""
    a = np.clip(np.asarray(action, np.float32), -1.0, 1.0)
    return np.array([a[0], a[1], a[2], -1.0 if a[6] > 0 else 1.0], np.float32)


def write_split_index(split_dir):
    """ep_start_end_ids, ep_lens, language annotations and statistics of a split, from the
    per-demo records in .done/."""
    done_dir = os.path.join(split_dir, ".done")
    records = []
    for name in sorted(os.listdir(done_dir)) if os.path.isdir(done_dir) else []:
        with open(os.path.join(done_dir, name)) as f:
            records.append(json.load(f))
    records = [r for r in records if r["kept"]]
    records.sort(key=lambda r: r["start"])
    ids = np.array([[r["start"], r["end"]] for r in records], np.int64).reshape(-1, 2)
    save_atomic_npy(os.path.join(split_dir, "ep_start_end_ids.npy"), ids)
    save_atomic_npy(os.path.join(split_dir, "ep_lens.npy"), ids[:, 1] - ids[:, 0] + 1)
    os.makedirs(os.path.join(split_dir, "lang_annotations"), exist_ok=True)
    lang = {
        "language": {
            "ann": [r["instruction"] for r in records],
            "task": [r["task"] for r in records],
            # CALVIN stores sentence embeddings here; the suite has none (the policy encodes the
            # text itself), so each is zeros of CALVIN's size.
            "emb": np.zeros((len(records), 1, 384), np.float32),
        },
        "info": {"indx": [(r["start"], r["end"]) for r in records], "episodes": []},
    }
    save_atomic_npy(os.path.join(split_dir, "lang_annotations", "auto_lang_ann.npy"), lang, allow_pickle=True)
    robot = [np.load(os.path.join(split_dir, f"episode_{r['start']:07d}.npz"))["robot_obs"] for r in records]
    mean = np.mean(robot, 0) if robot else np.zeros(15)
    std = np.std(robot, 0) + 1e-6 if robot else np.ones(15)
    with open(os.path.join(split_dir, "statistics.yaml"), "w") as f:
        f.write(
            "robot_obs:\n  - _target_: calvin_agent.utils.transforms.NormalizeVector\n"
            f"    mean: {[round(float(x), 6) for x in mean]}\n    std: {[round(float(x), 6) for x in std]}\n"
            "act_min_bound: [-1.0, -1.0, -1.0, 0.0, 0.0, 0.0, -1.0]\n"
            "act_max_bound: [1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0]\n"
        )
    here = os.path.dirname(os.path.abspath(__file__))
    subprocess.run([sys.executable, os.path.join(here, "..", "calvin_to_json.py"), split_dir], check=True)
    return len(records)


def collect(args):
    warnings.filterwarnings("ignore", message="Constant\\(s\\) may be too high")
    from metaworld import policies
    from metaworld.env_dict import ALL_V3_ENVIRONMENTS_GOAL_OBSERVABLE as ENVS

    tasks = args.tasks.split(",") if args.tasks else list(TASKS)
    unknown = [t for t in tasks if t not in TASKS]
    if unknown:
        sys.exit(f"unknown task(s) {unknown}; the suite has {list(TASKS)}")
    summary = {"kept": 0, "failed": 0, "skipped": 0, "frames": 0}
    for split, n in (("training", args.demos), ("validation", args.val_demos)):
        split_dir = os.path.join(args.out, split)
        os.makedirs(os.path.join(split_dir, ".done"), exist_ok=True)
        for k, task in enumerate(tasks):
            policy_cls, task_name, templates = TASKS[task]
            env = ENVS[f"{task}-v3-goal-observable"](seed=args.seed)
            cams = Cameras(env, args.size)
            policy = getattr(policies, policy_cls)()
            for d in range(n):
                marker = os.path.join(split_dir, ".done", f"{task}-{d:04d}.json")
                if os.path.exists(marker):
                    summary["skipped"] += 1
                    continue
                # Distinct resets for training and validation demos.
                seed = (args.seed * 1_000_003 + (k * 1000 + d) * 2 + (split == "validation")) % (2**31)
                frames = record_demo(env, policy, cams, seed)
                start = (TASK_INDEX[task] * 1000 + d) * FRAMES_PER_DEMO
                record = {"task": task_name, "metaworld": task, "demo": d, "seed": seed, "kept": frames is not None}
                if frames is None:
                    summary["failed"] += 1
                else:
                    for i, f in enumerate(frames):
                        save_atomic_npz(os.path.join(split_dir, f"episode_{start + i:07d}.npz"), **f)
                    record.update(start=start, end=start + len(frames) - 1, instruction=templates[d % len(templates)])
                    summary["kept"] += 1
                    summary["frames"] += len(frames)
                tmp = marker + f".tmp-{os.getpid()}"
                with open(tmp, "w") as f:
                    json.dump(record, f)
                os.replace(tmp, marker)
            # Closed here, not at interpreter exit, where MuJoCo's EGL teardown fails noisily.
            cams.renderer.close()
        write_split_index(split_dir)
    print(json.dumps(summary))


TASK_INDEX = {t: i for i, t in enumerate(TASKS)}


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("collect", help="record the scripted experts in CALVIN's format")
    c.add_argument("--out", required=True)
    c.add_argument("--demos", type=int, default=10, help="training demos per task")
    c.add_argument("--val-demos", type=int, default=2, help="validation demos per task")
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--size", type=int, default=64, help="camera images are size x size")
    c.add_argument("--tasks", default="", help=f"comma-separated, from {','.join(TASKS)}")
    args = p.parse_args()
    if args.cmd == "collect":
        collect(args)


if __name__ == "__main__":
    main()
