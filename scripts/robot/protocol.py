#!/usr/bin/env python3
"""The harness side of the local policy protocol (docs/robot.md, crates/robot/src/protocol.rs).

A simulator harness starts the policy as a child process and exchanges frames with it over the
child's stdin and stdout. A frame is: u32 LE N (bytes that follow), u32 LE H (bytes of the JSON
header), the header (a JSON object with a "type"), then N - 4 - H payload bytes (camera images,
each [height, width, 3] uint8, located by the header's "images" entries).

Harness -> policy: hello, reset, step, close. Policy -> harness: ready, ack, action, error.
Standard library only, so that the protocol tests run wherever Python does.

    python3 scripts/robot/protocol.py --fake-harness      act as a harness on stdin/stdout
    python3 scripts/robot/protocol.py --fake-policy       act as a policy on stdin/stdout
    python3 -m unittest scripts/robot/test_protocol.py    the harness side against the fake policy
"""

import json
import struct
import subprocess
import sys

PROTOCOL = 1
MAX_FRAME = 64 << 20


class ProtocolError(Exception):
    """A malformed frame, or an error message from the other side."""


def write_frame(f, header, payload=b""):
    h = json.dumps(header, separators=(",", ":")).encode()
    f.write(struct.pack("<II", 4 + len(h) + len(payload), len(h)))
    f.write(h)
    f.write(payload)
    f.flush()


def _read_exact(f, n, what):
    out = b""
    while len(out) < n:
        chunk = f.read(n - len(out))
        if not chunk:
            raise ProtocolError(f"truncated {what}: {len(out)} of {n} bytes")
        out += chunk
    return out


def read_frame(f):
    """(header, payload), or None at a clean end of the stream."""
    first = f.read(4)
    if not first:
        return None
    if len(first) < 4:
        first += _read_exact(f, 4 - len(first), "frame length")
    (n,) = struct.unpack("<I", first)
    if not 4 <= n <= MAX_FRAME:
        raise ProtocolError(f"frame length {n} outside 4..={MAX_FRAME}")
    body = _read_exact(f, n, "frame")
    (h,) = struct.unpack("<I", body[:4])
    if 4 + h > n:
        raise ProtocolError(f"header length {h} exceeds the frame's {n} bytes")
    header = json.loads(body[4 : 4 + h])
    if not isinstance(header, dict) or "type" not in header:
        raise ProtocolError(f"header is not a message: {header!r}")
    return header, body[4 + h :]


def step_frame(t, robot_obs, images):
    """The header and payload of a step: images maps a camera name to (height, width, bytes)."""
    refs, payload = [], b""
    for name, (height, width, data) in images.items():
        if len(data) != height * width * 3:
            raise ValueError(f"image {name}: {len(data)} bytes for {height}x{width}x3")
        refs.append({"name": name, "height": height, "width": width, "offset": len(payload)})
        payload += bytes(data)
    header = {"type": "step", "t": t, "robot_obs": [float(x) for x in robot_obs], "images": refs}
    return header, payload


class PolicyProcess:
    """A policy child process, driven by a harness."""

    def __init__(self, command, suite, action_dim, robot_obs_dim, cameras):
        self.proc = subprocess.Popen(command, stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        self.action_dim = action_dim
        self.name = self._call(
            {
                "type": "hello",
                "protocol": PROTOCOL,
                "suite": suite,
                "action_dim": action_dim,
                "robot_obs_dim": robot_obs_dim,
                "cameras": {k: [int(h), int(w)] for k, (h, w) in cameras.items()},
            },
            b"",
            "ready",
        )["name"]

    def _call(self, header, payload, want):
        write_frame(self.proc.stdin, header, payload)
        got = read_frame(self.proc.stdout)
        if got is None:
            raise ProtocolError(f"the policy exited after `{header['type']}` (code {self.proc.wait()})")
        reply, _ = got
        if reply["type"] == "error":
            raise ProtocolError(f"the policy refused `{header['type']}`: {reply['message']}")
        if reply["type"] != want:
            raise ProtocolError(f"expected `{want}`, got `{reply['type']}`")
        return reply

    def reset(self, instruction, task):
        self._call({"type": "reset", "instruction": instruction, "task": task}, b"", "ack")

    def step(self, t, robot_obs, images):
        header, payload = step_frame(t, robot_obs, images)
        action = self._call(header, payload, "action")["action"]
        if len(action) != self.action_dim:
            raise ProtocolError(f"action of {len(action)} numbers, expected {self.action_dim}")
        return action

    def close(self):
        try:
            write_frame(self.proc.stdin, {"type": "close"})
            self.proc.stdin.close()
        except BrokenPipeError:
            pass
        return self.proc.wait()


def fake_policy(inp, out):
    """A policy that answers each step with the first action_dim robot_obs values plus the mean
    byte of each image (in camera-name order) added to the first value."""
    hello, _ = read_frame(inp)
    if hello.get("type") != "hello" or hello.get("protocol") != PROTOCOL:
        write_frame(out, {"type": "error", "message": f"expected hello of protocol {PROTOCOL}"})
        return 1
    write_frame(out, {"type": "ready", "protocol": PROTOCOL, "name": "fake"})
    dim = hello["action_dim"]
    while True:
        got = read_frame(inp)
        if got is None:
            return 0
        header, payload = got
        kind = header["type"]
        if kind == "close":
            return 0
        if kind == "reset":
            write_frame(out, {"type": "ack"})
        elif kind == "step":
            action = (list(header["robot_obs"]) + [0.0] * dim)[:dim]
            for im in sorted(header["images"], key=lambda i: i["name"]):
                n = im["height"] * im["width"] * 3
                data = payload[im["offset"] : im["offset"] + n]
                action[0] += sum(data) / max(len(data), 1)
            write_frame(out, {"type": "action", "action": action})
        else:
            write_frame(out, {"type": "error", "message": f"unexpected {kind}"})
            return 1


def fake_harness(inp, out):
    """A harness for a policy on the other end of stdin/stdout (the Rust tests serve the idle
    policy to it): hello, one reset, three steps with 4x4 and 2x2 images, close. Prints the
    actions to stderr as JSON and exits 0 if every reply came in order."""
    cams = {"rgb_static": (4, 4), "rgb_gripper": (2, 2)}
    write_frame(out, {"type": "hello", "protocol": PROTOCOL, "suite": "metaworld", "action_dim": 7,
                      "robot_obs_dim": 3, "cameras": {k: list(v) for k, v in cams.items()}})
    ready, _ = read_frame(inp)
    assert ready["type"] == "ready", ready
    write_frame(out, {"type": "reset", "instruction": "open the drawer", "task": "open_drawer"})
    assert read_frame(inp)[0]["type"] == "ack"
    actions = []
    for t in range(3):
        images = {k: (h, w, bytes([t + 10 * i] * (h * w * 3))) for i, (k, (h, w)) in enumerate(cams.items())}
        header, payload = step_frame(t, [0.1 * t, 0.2, 0.3], images)
        write_frame(out, header, payload)
        reply, _ = read_frame(inp)
        assert reply["type"] == "action", reply
        actions.append(reply["action"])
    write_frame(out, {"type": "close"})
    print(json.dumps({"policy": ready["name"], "actions": actions}), file=sys.stderr)
    return 0


if __name__ == "__main__":
    if sys.argv[1:] == ["--fake-policy"]:
        sys.exit(fake_policy(sys.stdin.buffer, sys.stdout.buffer))
    if sys.argv[1:] == ["--fake-harness"]:
        sys.exit(fake_harness(sys.stdin.buffer, sys.stdout.buffer))
    sys.exit(__doc__)
