#!/usr/bin/env python3
"""Generate a synthetic AssemblyHands + Assembly101 download at a realistic size.

The output is laid out like the official download that
`exo2egopose prepare assemblyhands --src SRC --exo-frames EXO` reads
(crates/datasets/src/prepare/assemblyhands.rs), with the files, key names and value shapes of
the test fixture (crates/datasets/tests/support/assemblyhands.rs), scaled up:

    OUT/src/annotations/{train,val}/assemblyhands_{split}_ego_data_v1-1.json
        images (id, file_name, width, height, seq_name, camera, frame_idx) and annotations
        (id, image_id, bbox, joint_valid with 42 flags), one pair per annotated frame and ego camera
    OUT/src/annotations/{train,val}/assemblyhands_{split}_joint_3d_v1-1.json
        annotations.<seq>.<frame:06> = {world_coord: 42 x [x, y, z] mm, joint_valid: 42 flags}
    OUT/src/annotations/{train,val}/assemblyhands_{split}_ego_calib_v1-1.json
        calibration.<seq> = {intrinsics: {<cam>_mono10bit: K}, extrinsics: {<frame:06>: {<cam>_mono10bit: [R|t]}}}
    OUT/src/images/ego_images_rectified/{split}/<seq>/HMC_21179183_mono10bit/<frame:06>.jpg
        8x8 grayscale JPEGs, only at the first frame of each action segment (the reader shows the
        nearest earlier image for the other frames), all hard links of a few files
    OUT/src/videos/exo_videos_rectified/<seq>/calib.txt      the 8 static exo cameras' K and [R|t]
    OUT/src/fine-grained-annotations/{train,validation}.csv  Assembly101 fine-grained segments
        (30 fps), each listed once per view (14 columns), a few also in the 13-column zero-padded
        layout, plus segments of sequences AssemblyHands does not annotate
    OUT/exo-frames/<seq>/<camera>/<video frame:06>.png       8x8 PNGs (hard links), every 30 fps
        video frame of the annotated span, for --exo-cameras cameras per sequence

Each sequence has --frames-per-sequence annotated frames, every second frame of the 60 fps
timeline (as the fixture), with both hands in front of a moving head camera (world -> camera
rotations are rotations; a few joints occluded, now and then a hand out of view or left with 9
valid joints, which prepare's hand filter removes, and rarely a frame without an extrinsic). The
action segments tile the annotated span with short gaps, so almost every segment becomes an
episode. A fifth of the sequences (--val-fraction) are val, the rest train. Everything follows
from --seed (Python's random module); the output is byte-identical for the same options.

Options:
    --out DIR                  where to write (DIR/src and DIR/exo-frames); required
    --sequences N              number of annotated sequences (default 100)
    --frames-per-sequence N    annotated 60 fps frames per sequence (default 2000)
    --seed S                   seed of everything random (default 0)
    --val-fraction F           share of the sequences in val (default 0.2)
    --ego-cameras K            ego cameras listed per frame in ego_data and ego_calib, 1-4
                               (default 1, as the fixture; prepare reads e4 = HMC_21179183)
    --exo-cameras K            exo cameras with extracted frames per sequence, 1-8 (default 1)
    --views K                  rows per segment in the Assembly101 CSVs, 1-12 (default 12)
    --other-sequences N        Assembly101-only sequences per split in the CSVs (default 10)

Measuring prepare's peak memory (200,000 annotated frames by default; 25 sequences give 50,000):

    python3 scripts/gen_assemblyhands_scale.py --out /tmp/ah-scale
    cargo build --release -p exo2egopose
    /usr/bin/time -v target/release/exo2egopose prepare assemblyhands \\
        --src /tmp/ah-scale/src --exo-frames /tmp/ah-scale/exo-frames --out /tmp/ah-scale-out
    # read "Maximum resident set size (kbytes)" and "Elapsed (wall clock) time"
    rm -rf /tmp/ah-scale /tmp/ah-scale-out
"""

import argparse
import math
import os
import random
import struct
import sys
import zlib

VERSION = "v1-1"
EGO_SERIALS = ["HMC_21179183", "HMC_21176875", "HMC_21176623", "HMC_21110305"]  # e4 first
EXO_CAMERAS = [
    "C10095_rgb", "C10115_rgb", "C10118_rgb", "C10119_rgb",
    "C10379_rgb", "C10390_rgb", "C10395_rgb", "C10404_rgb",
]
IMG = 8  # ego and exo images are IMG x IMG pixels
EGO_K = [[6.0, 0.0, 4.0], [0.0, 6.0, 4.0], [0.0, 0.0, 1.0]]

# The fixture's canonical right hand (InterHand order, wrist last), mm.
HAND = [
    [32.0, 0.0, 12.0], [25.0, -15.0, 10.0], [15.0, -30.0, 8.0], [0.0, -45.0, 5.0],
    [11.0, 100.0, 0.0], [10.0, 82.0, 0.0], [8.0, 60.0, 0.0], [5.0, 25.0, 0.0],
    [-15.0, 112.0, 0.0], [-15.0, 92.0, 0.0], [-15.0, 68.0, 0.0], [-15.0, 30.0, 0.0],
    [-37.0, 98.0, 0.0], [-36.0, 80.0, 0.0], [-35.0, 58.0, 0.0], [-33.0, 25.0, 0.0],
    [-56.0, 70.0, 0.0], [-54.0, 55.0, 0.0], [-52.0, 40.0, 0.0], [-48.0, 15.0, 0.0],
    [-20.0, -60.0, 0.0],
]
# Centred on the middle of the hand, so a rotation keeps it compact; the left hand is mirrored.
_C = [sum(h[i] for h in HAND) / 21.0 for i in range(3)]
RIGHT = [[h[0] - _C[0], h[1] - _C[1], h[2] - _C[2]] for h in HAND]
LEFT = [[-p[0], p[1], p[2]] for p in RIGHT]

VERBS = ["pick up", "put down", "screw", "unscrew", "attach", "detach", "position", "inspect",
         "push", "pull", "rotate", "remove", "hold", "adjust", "tighten", "loosen"]
NOUNS = ["screwdriver", "wheel", "cabin", "chassis", "bolt", "nut", "arm", "bucket", "base",
         "roof", "boom", "wheel, front", "wheel, rear", "interior", "ladder", "light", "hook",
         "blade", "track", "bumper"]
TOYS = [("a23", "truck"), ("c11b", "dump truck"), ("b06", "excavator"), ("a01", "crane"),
        ("c04", "bulldozer"), ("b08", "loader"), ("a15", "fire truck"), ("c12", "roller")]


# ----------------------------------------------------------------------------- tiny images

def jpeg_gray(w, h, value):
    """A baseline grayscale JPEG of a constant value (w, h multiples of 8)."""
    dc_counts = [0, 1, 5, 1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0, 0, 0]  # JPEG Annex K luminance DC
    dc_vals = list(range(12))
    codes, code, k = {}, 0, 0
    for length in range(1, 17):
        for _ in range(dc_counts[length - 1]):
            codes[dc_vals[k]] = (code, length)
            code += 1
            k += 1
        code <<= 1
    ac_counts = [1] + [0] * 15  # one code: end of block ("0")
    bits = []

    def put(v, n):
        for i in range(n - 1, -1, -1):
            bits.append((v >> i) & 1)

    blocks = (w // 8) * (h // 8)
    dc = 8 * (value - 128)  # F(0,0) of a constant block, quantiser 1
    prev = 0
    for _ in range(blocks):
        diff = dc - prev
        prev = dc
        cat = abs(diff).bit_length()
        c, n = codes[cat]
        put(c, n)
        if cat:
            put(diff if diff > 0 else diff + (1 << cat) - 1, cat)
        put(0, 1)  # EOB
    while len(bits) % 8:
        bits.append(1)
    data = bytearray()
    for i in range(0, len(bits), 8):
        b = int("".join(map(str, bits[i:i + 8])), 2)
        data.append(b)
        if b == 0xFF:
            data.append(0)

    def seg(marker, payload):
        return struct.pack(">BBH", 0xFF, marker, len(payload) + 2) + payload

    out = b"\xff\xd8"
    out += seg(0xE0, b"JFIF\x00\x01\x01\x00\x00\x01\x00\x01\x00\x00")
    out += seg(0xDB, b"\x00" + b"\x01" * 64)
    out += seg(0xC0, struct.pack(">BHHB", 8, h, w, 1) + b"\x01\x11\x00")
    out += seg(0xC4, b"\x00" + bytes(dc_counts) + bytes(dc_vals))
    out += seg(0xC4, b"\x10" + bytes(ac_counts) + b"\x00")
    out += seg(0xDA, b"\x01\x01\x00\x00\x3f\x00")
    return out + bytes(data) + b"\xff\xd9"


def png_rgb(w, h, rgb):
    """An RGB PNG of a constant colour."""
    raw = b"".join(b"\x00" + bytes(rgb) * w for _ in range(h))

    def chunk(kind, payload):
        return (struct.pack(">I", len(payload)) + kind + payload
                + struct.pack(">I", zlib.crc32(kind + payload) & 0xFFFFFFFF))

    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b""))


class Linker:
    """Places many copies of a few files as hard links (copies where links are refused)."""

    def __init__(self, store):
        self.store = store
        self.made = set()
        self.files = 0
        os.makedirs(store, exist_ok=True)

    def place(self, name, content, path):
        master = os.path.join(self.store, name)
        if master not in self.made:
            with open(master, "wb") as f:
                f.write(content)
            self.made.add(master)
        d = os.path.dirname(path)
        if d not in self.made:
            os.makedirs(d, exist_ok=True)
            self.made.add(d)
        try:
            os.link(master, path)
        except OSError:
            with open(path, "wb") as f:
                f.write(content)
        self.files += 1


# ----------------------------------------------------------------------------- geometry

def rot(yaw, pitch, roll):
    """Rz(roll) . Rx(pitch) . Ry(yaw), a rotation matrix (rows)."""
    cy, sy = math.cos(yaw), math.sin(yaw)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cr, sr = math.cos(roll), math.sin(roll)
    ry = [[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]]
    rx = [[1.0, 0.0, 0.0], [0.0, cp, -sp], [0.0, sp, cp]]
    rz = [[cr, -sr, 0.0], [sr, cr, 0.0], [0.0, 0.0, 1.0]]
    return matmul(rz, matmul(rx, ry))


def matmul(a, b):
    return [[sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)] for i in range(3)]


def transpose(a):
    return [[a[j][i] for j in range(3)] for i in range(3)]


def matvec(a, v):
    return [a[0][0] * v[0] + a[0][1] * v[1] + a[0][2] * v[2],
            a[1][0] * v[0] + a[1][1] * v[1] + a[1][2] * v[2],
            a[2][0] * v[0] + a[2][1] * v[1] + a[2][2] * v[2]]


class Smooth:
    """A smooth random signal: a sum of three sinusoids of random phase and period."""

    def __init__(self, rng, amp, period_lo, period_hi):
        self.parts = [(amp * rng.uniform(0.3, 1.0) / 3.0, 2 * math.pi / rng.uniform(period_lo, period_hi),
                       rng.uniform(0, 2 * math.pi)) for _ in range(3)]

    def __call__(self, t):
        return sum(a * math.sin(w * t + p) for a, w, p in self.parts)


def fmt(x, d):
    s = f"{x:.{d}f}"
    return "0." + "0" * d if s == "-0." + "0" * d else s


def fmt_rt(r, t):
    return "[" + ", ".join("[" + ", ".join([fmt(r[i][0], 9), fmt(r[i][1], 9), fmt(r[i][2], 9), fmt(t[i], 4)]) + "]"
                           for i in range(3)) + "]"


def fmt_k(k):
    return "[" + ", ".join("[" + ", ".join(repr(x) for x in row) + "]" for row in k) + "]"


# ----------------------------------------------------------------------------- one sequence

class Sequence:
    def __init__(self, idx, split, seed, nframes):
        rng = random.Random(seed * 1_000_003 + idx)
        self.rng = rng
        self.split = split
        subject = 9000 + idx
        self.toy, self.toy_name = TOYS[idx % len(TOYS)]
        day = 1 + idx % 28
        month = 1 + (idx // 28) % 12
        self.name = (f"nusar-2021_action_both_{subject}-{self.toy}_{subject}_user_id_2021-"
                     f"{month:02d}-{day:02d}_{rng.randrange(8, 18):02d}{rng.randrange(60):02d}{rng.randrange(60):02d}")
        self.first = 2 * rng.randrange(100, 800)  # first annotated 60 fps frame (even)
        self.frames = [self.first + 2 * i for i in range(nframes)]
        self.video_frames = nframes  # 30 fps exo video from the first annotated frame
        self.segments = self._segments(rng)

    def _segments(self, rng):
        """Fine-grained segments (30 fps, inclusive) tiling the annotated span with short gaps."""
        lo = self.first // 2
        hi = (self.frames[-1] + 1) // 2
        out = []
        s = lo + rng.randrange(0, 4)
        while True:
            length = int(min(240, max(12, rng.lognormvariate(math.log(50), 0.6))))
            e = s + length - 1
            if e > hi:
                break
            v = rng.randrange(len(VERBS))
            n = rng.randrange(len(NOUNS))
            out.append((s, e, v, n))
            s = e + 1 + (0 if rng.random() < 0.6 else rng.randrange(1, 12))
        return out


def hand_states(rng, n):
    """Per frame: 'ok', 'absent' (out of view) or 'weak' (9 valid joints); runs, mostly ok."""
    out = []
    state = "ok"
    for _ in range(n):
        if rng.random() < 1 / 150:
            r = rng.random()
            state = "absent" if r < 0.25 else ("weak" if r < 0.30 else "ok")
        elif state != "ok" and rng.random() < 1 / 30:
            state = "ok"
        out.append(state)
    return out


def write_split(split, seqs, src, opts, linker, jpegs, pngs):
    ann_dir = os.path.join(src, "annotations", split)
    os.makedirs(ann_dir, exist_ok=True)
    path = lambda what: os.path.join(ann_dir, f"assemblyhands_{split}_{what}_{VERSION}.json")
    cams = EGO_SERIALS[:opts.ego_cameras]
    ego = open(path("ego_data"), "w", encoding="utf-8")
    j3d = open(path("joint_3d"), "w", encoding="utf-8")
    cal = open(path("ego_calib"), "w", encoding="utf-8")

    # ego_data images (no randomness: one per annotated frame and ego camera).
    ego.write('{"images": [')
    i = 0
    for sq in seqs:
        for f in sq.frames:
            for cam in cams:
                file = f"ego_images_rectified/{split}/{sq.name}/{cam}_mono10bit/{f:06d}.jpg"
                ego.write((", " if i else "")
                          + f'{{"id": {i}, "file_name": "{file}", "width": {IMG}, "height": {IMG}, '
                          f'"seq_name": "{sq.name}", "camera": "{cam}", "frame_idx": {f}}}')
                i += 1
    ego.write('], "annotations": [')
    j3d.write('{"annotations": {')
    cal.write('{"calibration": {')

    i = 0
    stats = {"frames": 0, "ego_images": 0, "no_extrinsic": 0}
    for si, sq in enumerate(seqs):
        rng = sq.rng
        n = len(sq.frames)
        states = [hand_states(rng, n), hand_states(rng, n)]
        head = [Smooth(rng, a, 300, 3000) for a in (0.35, 0.25, 0.08)]  # yaw, pitch, roll (rad)
        headpos = [Smooth(rng, a, 400, 4000) for a in (120.0, 60.0, 80.0)]
        base = [rng.uniform(-200, 200), rng.uniform(300, 500), rng.uniform(-200, 200)]
        # Each hand: root in the camera (mm) and its rotation (rad), smooth over time.
        roots = [[Smooth(rng, 40, 60, 600), Smooth(rng, 30, 60, 600), Smooth(rng, 60, 60, 600)]
                 for _ in range(2)]
        turns = [[Smooth(rng, 0.6, 80, 800) for _ in range(3)] for _ in range(2)]
        centre = [[75.0, 60.0, 430.0], [-75.0, 60.0, 430.0]]
        # Other ego cameras sit a little beside the first, rotated a little.
        offsets = [(rot(0.15 * c, 0.05 * c, 0.0), [40.0 * c, 10.0 * c, 0.0]) for c in range(len(cams))]
        seq_frames = {}
        j3d.write((", " if si else "") + f'"{sq.name}": {{')
        cal.write((", " if si else "") + f'"{sq.name}": {{"intrinsics": {{'
                  + ", ".join(f'"{c}_mono10bit": {fmt_k(EGO_K)}' for c in cams) + '}, "extrinsics": {')
        first_ext = True
        for fi, f in enumerate(sq.frames):
            t = float(f)
            r = rot(head[0](t), head[1](t) + 0.5, head[2](t))  # looking down at the table
            c = [base[0] + headpos[0](t), base[1] + headpos[1](t), base[2] + headpos[2](t)]
            tvec = [-x for x in matvec(r, c)]  # x_cam = R x_world + t
            rt = transpose(r)
            coords = []
            valid = []
            boxes = []
            for h, canon in enumerate((RIGHT, LEFT)):
                state = states[h][fi]
                if state == "absent":
                    coords += ["[0.0, 0.0, 0.0]"] * 21
                    valid += [0] * 21
                    boxes.append("null")
                    continue
                hr = rot(*(s(t) for s in turns[h]))
                root = [centre[h][k] + roots[h][k](t) for k in range(3)]
                m = matmul(rt, hr)  # world = R^T (Rh p + root - t)
                o = matvec(rt, [root[k] - tvec[k] for k in range(3)])
                us, vs = [], []
                for p in canon:
                    w = matvec(m, p)
                    coords.append(f"[{fmt(w[0] + o[0], 4)}, {fmt(w[1] + o[1], 4)}, {fmt(w[2] + o[2], 4)}]")
                    q = matvec(hr, p)
                    z = q[2] + root[2]
                    us.append(EGO_K[0][0] * (q[0] + root[0]) / z + EGO_K[0][2])
                    vs.append(EGO_K[1][1] * (q[1] + root[1]) / z + EGO_K[1][2])
                flags = [1] * 21
                if state == "weak":
                    for j in rng.sample(range(20), 12):  # 9 valid joints: the filter removes it
                        flags[j] = 0
                elif rng.random() < 0.3:
                    for j in rng.sample(range(20), rng.randrange(1, 6)):  # occluded fingers
                        flags[j] = 0
                valid += flags
                boxes.append(f"[{min(us):.2f}, {min(vs):.2f}, {max(us):.2f}, {max(vs):.2f}]")
            key = f"{f:06d}"
            jv = "[" + ", ".join(map(str, valid)) + "]"
            j3d.write((", " if fi else "") + f'"{key}": {{"world_coord": [' + ", ".join(coords)
                      + f'], "joint_valid": {jv}}}')
            for cam in cams:
                ego.write((", " if i else "") + f'{{"id": {i}, "image_id": {i}, "bbox": '
                          f'{{"right": {boxes[0]}, "left": {boxes[1]}}}, "joint_valid": {jv}}}')
                i += 1
            if rng.random() < 0.002:
                stats["no_extrinsic"] += 1
            else:
                exts = []
                for cam, (dr, dt) in zip(cams, offsets):
                    rc = matmul(dr, r)
                    tc = [a + b for a, b in zip(matvec(dr, tvec), dt)]
                    exts.append(f'"{cam}_mono10bit": {fmt_rt(rc, tc)}')
                cal.write(("" if first_ext else ", ") + f'"{key}": {{' + ", ".join(exts) + "}")
                first_ext = False
            seq_frames[f] = True
            stats["frames"] += 1
        j3d.write("}")
        cal.write("}}")
        # Ego images: the first annotated frame of every segment.
        img_dir = os.path.join(src, "images", "ego_images_rectified", split, sq.name, f"{cams[0]}_mono10bit")
        for s, e, _, _ in sq.segments:
            f = 2 * s
            while f not in seq_frames and f <= 2 * e + 1:
                f += 1
            if f in seq_frames:
                name, content = jpegs[f % len(jpegs)]
                linker.place(name, content, os.path.join(img_dir, f"{f:06d}.jpg"))
                stats["ego_images"] += 1
        # Exo: calib.txt of the 8 static cameras, frames of the chosen ones.
        vdir = os.path.join(src, "videos", "exo_videos_rectified", sq.name)
        os.makedirs(vdir, exist_ok=True)
        with open(os.path.join(vdir, "calib.txt"), "w", encoding="utf-8") as fc:
            for ci, camname in enumerate(EXO_CAMERAS):
                a = 2 * math.pi * ci / len(EXO_CAMERAS)
                rx = rot(a, 0.6, 0.0)
                tx = [0.0, 0.0, 1500.0]
                fc.write(f"{camname}\n4 0 4\n0 4 4\n0 0 1\n0 0 0 0\n"
                         + "".join(" ".join(f"{v:.9f}" for v in rx[k]) + f" {tx[k]:.4f}\n" for k in range(3))
                         + "\n")
        chosen = rng.sample(EXO_CAMERAS, opts.exo_cameras)
        for camname in chosen:
            d = os.path.join(opts.out, "exo-frames", sq.name, camname)
            for v in range(sq.video_frames):
                name, content = pngs[v % len(pngs)]
                linker.place(name, content, os.path.join(d, f"{v:06d}.png"))
    ego.write('], "categories": [{"id": 1, "name": "hand"}]}')
    j3d.write("}}")
    cal.write("}}")
    for fh in (ego, j3d, cal):
        fh.close()
    return stats


def write_actions(path, seqs, others, rng, views):
    """Assembly101 fine-grained CSV: every segment once per view, a few also zero-padded."""
    all_views = EXO_CAMERAS + [f"{s}_mono10bit" for s in EGO_SERIALS]
    header = ("id,video,start_frame,end_frame,action_id,verb_id,noun_id,action_cls,verb_cls,"
              "noun_cls,toy_id,toy_name,is_shared,is_RGB\n")
    rows = 0
    with open(path, "w", encoding="utf-8", newline="") as f:
        f.write(header)
        for name, toy, toy_name, segments in [(s.name, s.toy, s.toy_name, s.segments) for s in seqs] + others:
            vs = all_views[:views]
            for s, e, v, n in segments:
                action = v * len(NOUNS) + n
                text = f"{VERBS[v]} {NOUNS[n]}"
                q = lambda x: f'"{x}"' if "," in x else x
                shared = int(rng.random() < 0.5)
                for view in vs:
                    rgb = 0 if view.startswith("HMC_") else 1
                    f.write(f"{rows},{name}/{view}.mp4,{s},{e},{action},{v},{n},{q(text)},{VERBS[v]},"
                            f"{q(NOUNS[n])},{toy},{toy_name},{shared},{rgb}\n")
                    rows += 1
                if rng.random() < 0.01:
                    f.write(f"{rows:07d},{name},{s:09d},{e:09d},{action:04d},{v:04d},{n:04d},{q(text)},"
                            f"{VERBS[v]},{q(NOUNS[n])},{toy},{toy_name},{shared}\n")
                    rows += 1
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--sequences", type=int, default=100)
    ap.add_argument("--frames-per-sequence", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--val-fraction", type=float, default=0.2)
    ap.add_argument("--ego-cameras", type=int, default=1, choices=range(1, 5))
    ap.add_argument("--exo-cameras", type=int, default=1, choices=range(1, 9))
    ap.add_argument("--views", type=int, default=12, choices=range(1, 13))
    ap.add_argument("--other-sequences", type=int, default=10)
    opts = ap.parse_args()
    if opts.sequences < 1 or opts.frames_per_sequence < 200:
        sys.exit("need at least 1 sequence and 200 frames per sequence")
    src = os.path.join(opts.out, "src")
    if os.path.exists(opts.out) and os.listdir(opts.out):
        sys.exit(f"{opts.out} exists and is not empty")
    rng = random.Random(opts.seed)
    order = list(range(opts.sequences))
    rng.shuffle(order)
    n_val = min(opts.sequences - 1, max(1 if opts.sequences > 1 else 0, round(opts.sequences * opts.val_fraction)))
    val_idx = set(order[:n_val])
    seqs = [Sequence(i, "val" if i in val_idx else "train", opts.seed, opts.frames_per_sequence)
            for i in range(opts.sequences)]
    linker = Linker(os.path.join(opts.out, ".masters"))
    jpegs = [(f"ego{k}.jpg", jpeg_gray(IMG, IMG, 60 + 40 * k)) for k in range(4)]
    pngs = [(f"exo{k}.png", png_rgb(IMG, IMG, (30 * k, 90, 160))) for k in range(4)]
    total = {"frames": 0, "ego_images": 0, "no_extrinsic": 0}
    actions = os.path.join(src, "fine-grained-annotations")
    os.makedirs(actions, exist_ok=True)
    rows = 0
    segs = 0
    for split, csv in (("train", "train.csv"), ("val", "validation.csv")):
        part = [s for s in seqs if s.split == split]
        stats = write_split(split, part, src, opts, linker, jpegs, pngs)
        for k in total:
            total[k] += stats[k]
        # Assembly101-only sequences (no AssemblyHands annotation) and, in every tenth
        # sequence, a segment beyond the annotated span.
        others = []
        for k in range(opts.other_sequences):
            o = Sequence(100_000 + 2 * k + (split == "val"), split, opts.seed, 400)
            others.append((o.name, o.toy, o.toy_name, o.segments))
        for k, s in enumerate(part):
            if k % 10 == 0:
                end = (s.frames[-1] + 1) // 2
                others.append((s.name, s.toy, s.toy_name, [(end + 100, end + 140, 0, 0)]))
        rows += write_actions(os.path.join(actions, csv), part, others, rng, opts.views)
        segs += sum(len(s.segments) for s in part)
    size = 0
    for root, _, files in os.walk(opts.out):
        for fn in files:
            size += os.lstat(os.path.join(root, fn)).st_size
    n_train = sum(s.split == "train" for s in seqs)
    print(f"{opts.sequences} sequences ({n_train} train, {opts.sequences - n_train} val), "
          f"{total['frames']} annotated frames, {segs} action segments of annotated sequences "
          f"({rows} CSV rows), {total['ego_images']} ego images, {linker.files} image files "
          f"(hard links), {total['no_extrinsic']} frames without an extrinsic; "
          f"{size / 1e6:.1f} MB of file content")
    print(f"prepare: exo2egopose prepare assemblyhands --src {src} "
          f"--exo-frames {os.path.join(opts.out, 'exo-frames')} --out OUT")


if __name__ == "__main__":
    main()
