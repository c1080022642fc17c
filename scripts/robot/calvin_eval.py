#!/usr/bin/env python3
"""CALVIN's long-horizon evaluation on its own simulator, driven by a served policy
(docs/robot.md "The real CALVIN simulator").

    PY scripts/robot/calvin_eval.py eval --calvin-env DIR --calvin DIR --out rollouts.json
        (--policy-json '["exo2egopose", "robot", "serve", "--run", "RUN"]' | --scripted turn_on_led)
        [--chains 5] [--max-steps 360] [--size 200] [--scene D] [--record DIR] [--work DIR]

--calvin-env is a checkout of github.com/mees/calvin_env (the simulator, its scenes and robot);
--calvin a checkout of github.com/mees/calvin (its calvin_models/ holds the evaluation: the chain
generator `calvin_agent/evaluation/multistep_sequences.py`, the initial states of
`calvin_agent/evaluation/utils.py`, the task oracle's config `conf/callbacks/rollout/tasks/
new_playtable_tasks.yaml` and the instructions `conf/annotations/new_playtable_validation.yaml`).
Both are used as they are: the chain generator is imported from the checkout; the two functions of
utils.py it needs are read from that file and run without the rest of the module (which imports
torch and CALVIN's models), with the FNV-1 hash that pyhash provides there written out below.

The loop is CALVIN's `evaluate_policy.evaluate_sequence`: per chain, `env.reset` to the chain's
initial state, then for each of its 5 subtasks the policy's `reset` with the subtask's first
validation instruction and at most --max-steps `step`s (CALVIN: 360), with no reset between
subtasks; a subtask succeeds as soon as the oracle reports it between the subtask's first and the
current state, and the chain stops at its first failure.

--scripted turn_on_led replaces the served policy by a scripted motion that reads the simulator's
state (the button's position) and presses the button, for checking the loop and the oracle; it
runs that subtask from a fixed initial state (LED off) as a chain of one. calvin_env must be a git repository for its hydra setup, so it is copied once into
--work (default: next to --out) and initialised there.
"""

import argparse
import ast
import contextlib
import json
import os
import shutil
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

from protocol import PolicyProcess  # noqa: E402

CHAIN_LEN = 5


def fnv1_32(text):
    """pyhash.fnv1_32 of a string (FNV-1: multiply, then xor, over its UTF-8 bytes)."""
    h = 0x811C9DC5
    for b in text.encode():
        h = (h * 0x01000193) & 0xFFFFFFFF
        h ^= b
    return h


@contextlib.contextmanager
def temp_seed(seed):
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


def calvin_functions(calvin):
    """CALVIN's chain generator and initial-state function, from the checkout."""
    import types

    models = os.path.join(calvin, "calvin_models")
    utils_path = os.path.join(models, "calvin_agent", "evaluation", "utils.py")
    # utils.py imports torch and CALVIN's models at the top; only two of its functions are
    # needed, so they are compiled from its source into a module of their own.
    tree = ast.parse(open(utils_path).read(), utils_path)
    keep = [n for n in tree.body if isinstance(n, ast.FunctionDef)
            and n.name in ("temp_seed", "get_env_state_for_initial_condition")]
    if len(keep) != 2:
        sys.exit(f"{utils_path}: temp_seed or get_env_state_for_initial_condition not found")
    utils = types.ModuleType("calvin_agent.evaluation.utils")
    utils.__dict__.update(np=np, pi=np.pi, contextlib=contextlib, hasher=fnv1_32)
    exec(compile(ast.Module(body=keep, type_ignores=[]), utils_path, "exec"), utils.__dict__)
    for name in ("calvin_agent", "calvin_agent.evaluation"):
        sys.modules.setdefault(name, types.ModuleType(name))
    sys.modules["calvin_agent.evaluation.utils"] = utils
    import importlib.util

    seq_path = os.path.join(models, "calvin_agent", "evaluation", "multistep_sequences.py")
    spec = importlib.util.spec_from_file_location("calvin_agent.evaluation.multistep_sequences", seq_path)
    seqs = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = seqs
    spec.loader.exec_module(seqs)
    return seqs.get_sequences, utils.get_env_state_for_initial_condition


def git_copy(calvin_env, work):
    repo = os.path.join(work, "calvin_env")
    if not os.path.isdir(os.path.join(repo, ".git")):
        tmp = repo + f".tmp-{os.getpid()}"
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.copytree(calvin_env, tmp, ignore=shutil.ignore_patterns(".git"))
        import git

        r = git.Repo.init(tmp)
        r.index.add(["setup.py"])
        r.index.commit("calvin_env snapshot")
        shutil.rmtree(repo, ignore_errors=True)
        os.replace(tmp, repo)
    return repo


def robot_config(load):
    """conf/robot/panda_longer_finger.yaml over its hydra default, panda.yaml."""
    from omegaconf import OmegaConf

    finger = load("robot", "panda_longer_finger.yaml")
    bases = [load("robot", f"{b}.yaml") for b in finger.pop("defaults", [])]
    return OmegaConf.merge(*bases, finger)


def make_env(repo, scene, size):
    """CALVIN's PlayTableSimEnv for scene `scene`, with the static and gripper cameras (square
    images of `size` px; 0 keeps CALVIN's 200 and 84)."""
    import hydra
    from omegaconf import OmegaConf

    sys.path.insert(0, repo)
    conf = os.path.join(repo, "conf")
    load = lambda *parts: OmegaConf.load(os.path.join(conf, *parts))  # noqa: E731
    cameras = {"static": load("cameras", "cameras", "static.yaml"), "gripper": load("cameras", "cameras", "gripper.yaml")}
    if size:
        for cam in cameras.values():
            cam.width, cam.height = size, size
    if os.path.exists(os.path.join(conf, "env", "play_table_env.yaml")):
        env = load("env", "play_table_env.yaml")
    else:
        # The settings of calvin_env's conf/env/play_table_env.yaml (missing from some copies:
        # a common .gitignore rule drops every `env/` folder).
        env = OmegaConf.create({"_target_": "calvin_env.envs.play_table_env.PlayTableSimEnv", "_recursive_": False,
                                "cameras": "${cameras}", "seed": "${seed}", "bullet_time_step": 240.0,
                                "use_vr": False, "show_gui": False, "robot_cfg": "${robot}",
                                "scene_cfg": "${scene}", "use_scene_info": False, "use_egl": False,
                                "control_freq": 30})
    root = OmegaConf.create({"seed": 0, "data_path": os.path.join(repo, "data"),
                             "robot": robot_config(load),
                             "scene": load("scene", f"calvin_scene_{scene}.yaml"), "cameras": cameras, "env": env})
    root.env.use_egl = False
    return hydra.utils.instantiate(root.env, show_gui=False, use_vr=False, use_scene_info=True)


def oracle_and_instructions(calvin):
    import hydra
    from omegaconf import OmegaConf

    conf = os.path.join(calvin, "calvin_models", "conf")
    tasks = hydra.utils.instantiate(OmegaConf.load(os.path.join(conf, "callbacks", "rollout", "tasks",
                                                                "new_playtable_tasks.yaml")))
    ann = OmegaConf.load(os.path.join(conf, "annotations", "new_playtable_validation.yaml"))
    return tasks, ann


class Served:
    """The policy process behind the protocol."""

    def __init__(self, command, obs):
        cams = {k: obs["rgb_obs"][k].shape[:2] for k in ("rgb_static", "rgb_gripper")}
        self.proc = PolicyProcess(command, "calvin", 7, 15, cams)
        self.name = self.proc.name

    def reset(self, instruction, task):
        self.proc.reset(instruction, task)

    def step(self, t, obs, env):
        images = {k: (*obs["rgb_obs"][k].shape[:2], np.ascontiguousarray(obs["rgb_obs"][k]).tobytes())
                  for k in ("rgb_static", "rgb_gripper")}
        return np.asarray(self.proc.step(t, obs["robot_obs"], images), np.float64)

    def close(self):
        return self.proc.close()


class Scripted:
    """A scripted motion from the simulator's state for `turn_on_led`: the TCP goes above the
    button (its link position read from pybullet), then down onto it, with relative actions
    (CALVIN's scaling: ±1 = 2 cm) and the start orientation; the gripper stays closed."""

    TASKS = ("turn_on_led",)

    def __init__(self, task):
        if task not in self.TASKS:
            sys.exit(f"--scripted {task}: one of {', '.join(self.TASKS)}")
        self.task = task
        self.name = f"scripted {task}"

    def reset(self, instruction, task):
        self.phase = 0

    def step(self, t, obs, env):
        import pybullet as p

        button = env.scene.buttons[0]
        pos = np.array(p.getLinkState(button.uid, button.joint_index, physicsClientId=env.cid)[0])
        plan = [pos + [0, 0, 0.06], pos]
        target = plan[min(self.phase, len(plan) - 1)]
        d = target - np.asarray(obs["robot_obs"][:3])
        if np.linalg.norm(d) < 0.005:
            self.phase += 1
        a = np.zeros(7)
        a[:3] = np.clip(d / 0.02, -1, 1)
        a[6] = -1
        return a

    def close(self):
        return 0


def evaluate(args):
    work = args.work or os.path.join(os.path.dirname(os.path.abspath(args.out)), ".calvin")
    os.makedirs(work, exist_ok=True)
    get_sequences, initial_state = calvin_functions(args.calvin)
    repo = git_copy(args.calvin_env, work)
    env = make_env(repo, args.scene, args.size)
    oracle, ann = oracle_and_instructions(args.calvin)
    if args.scripted:
        neutral = {"led": 0, "lightbulb": 0, "slider": "right", "drawer": "closed", "red_block": "table",
                   "blue_block": "table", "pink_block": "slider_right", "grasped": 0}
        chains = [(neutral, [args.scripted])] * args.chains
    else:
        np.random.seed(0)  # evaluate_policy: seed_everything(0) before get_sequences
        chains = get_sequences(args.chains)
    env.reset()
    obs = env.get_obs()
    policy = Scripted(args.scripted) if args.scripted else Served(json.loads(args.policy_json), obs)
    results, t0 = [], time.time()
    try:
        for c, (initial, sequence) in enumerate(chains):
            robot_obs, scene_obs = initial_state(initial)
            env.reset(robot_obs=robot_obs, scene_obs=scene_obs)
            frames, subtask_of = [], []
            done, steps = 0, []
            for i, subtask in enumerate(sequence):
                obs = env.get_obs()
                policy.reset(ann[subtask][0], subtask)
                start_info = env.get_info()
                ok = False
                for t in range(args.max_steps):
                    action = policy.step(t, obs, env)
                    if args.record:
                        frames.append(obs["rgb_obs"]["rgb_static"])
                        subtask_of.append(i)
                    obs, _, _, info = env.step(action)
                    if oracle.get_task_info_for_set(start_info, info, {subtask}):
                        ok = True
                        break
                steps.append(t + 1)
                if not ok:
                    break
                done += 1
            results.append({"tasks": list(sequence), "completed": done, "steps": steps})
            print(f"chain {c + 1}/{len(chains)}: {done}/{len(sequence)} ({', '.join(sequence[: done + 1])})",
                  file=sys.stderr, flush=True)
            if args.record and frames:
                os.makedirs(args.record, exist_ok=True)
                path = os.path.join(args.record, f"chain_{c:04d}.npz")
                tmp = path + f".tmp-{os.getpid()}.npz"
                np.savez_compressed(tmp, frames=np.stack(frames), subtask=np.array(subtask_of, np.int32))
                os.replace(tmp, path)
    finally:
        code = policy.close()
    result = {
        "suite": "calvin",
        "scene": args.scene,
        "policy": policy.name,
        "max_steps": args.max_steps,
        "size": args.size,
        "seconds": round(time.time() - t0, 1),
        "policy_exit": code,
        "chains": results,
    }
    tmp = args.out + f".tmp-{os.getpid()}"
    with open(tmp, "w") as f:
        json.dump(result, f, indent=1)
    os.replace(tmp, args.out)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    e = sub.add_parser("eval", help="run CALVIN's chains on its simulator")
    e.add_argument("--calvin-env", required=True, help="a checkout of mees/calvin_env")
    e.add_argument("--calvin", required=True, help="a checkout of mees/calvin (with calvin_models/)")
    e.add_argument("--out", required=True)
    e.add_argument("--policy-json", default="", help="the policy's command line as a JSON list")
    e.add_argument("--scripted", default="", help="a scripted subtask instead of a policy")
    e.add_argument("--chains", type=int, default=5)
    e.add_argument("--max-steps", type=int, default=360)
    e.add_argument("--size", type=int, default=0, help="square camera images of this size (0: CALVIN's)")
    e.add_argument("--scene", default="D")
    e.add_argument("--record", default="")
    e.add_argument("--work", default="")
    args = p.parse_args()
    if bool(args.policy_json) == bool(args.scripted):
        sys.exit("give one of --policy-json and --scripted")
    evaluate(args)


if __name__ == "__main__":
    main()
