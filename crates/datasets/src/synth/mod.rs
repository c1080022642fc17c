//! The synthetic ego-exo benchmark (docs/design.md §6): procedurally generated, deterministic from a
//! seed, written in the one episode format so every later stage runs the real pipeline.
//!
//! A table scene with 3–5 coloured objects; two articulated hands (21 joints each, anatomical bone
//! lengths, finger flexion) driven by scripted actions from a small grammar that also yields the
//! instruction; a head-mounted ego camera with a limited field of view that follows the active
//! hand(s) with a lag, sways and shakes; one or two static exo cameras that see the whole table;
//! frames rendered from every view by a small rasteriser (`render`).
//!
//! **Validity rule** (what an annotation pipeline would give): a joint is valid in a frame iff it
//! lies in front of the ego camera, projects inside the ego image and is not hidden behind the
//! table or an object (depth test with a 15 mm margin); a hand with fewer than 4 valid joints is
//! absent (all 42/21 entries invalid); and each episode has 0–2 annotation gaps of 3–8 frames in
//! which one hand is absent.
//!
//! **The premise**: the ego camera looks where the hands are, lagging behind them, so when an
//! instruction starts its target object is often outside the ego view, while the exo view sees
//! the whole table. [`Summary`] measures it.

pub mod hand;
pub mod noise;
pub mod render;
pub mod script;

use crate::error::{DatasetError, Result};
use crate::format::{
    Alignment, EgoCamera, EpisodeArrays, EpisodeEntry, EpisodeMeta, ExoCamera, Instruction, Manifest,
    frame_path, make_manifest, write_episode, write_manifest,
};
use crate::image::{RgbImage, write_png};
use hand::{HandShape, joints};
use hands::camera::{Vec3, add, axis_angle, mat_mul, mat_vec, scale};
use hands::{Hand, Intrinsics, NUM_JOINTS, Pose, Rigid, Validity};
use noise::Smooth;
use render::{Canvas, NEAR};
use script::{Hands, Script, Shape, TABLE_X, TABLE_Y_FAR, TABLE_Y_NEAR};
use std::path::Path;
use util::fsio::{replace_dir, temp_sibling};
use util::rng::SplitMix64;

/// Generator settings (`exo2egopose synth` flags).
#[derive(Debug, Clone, PartialEq)]
pub struct SynthConfig {
    /// Number of episodes (split 70/15/15 into train/val/test, at least one each when ≥ 3).
    pub episodes: usize,
    /// Seed: the same seed gives byte-identical output.
    pub seed: u64,
    /// Width and height of every rendered frame, pixels.
    pub image_size: u32,
    /// Frames per second.
    pub fps: f64,
    /// Number of static exo cameras (1 or 2).
    pub exo_views: usize,
    /// Horizontal field of view of the ego camera, degrees.
    pub ego_fov_deg: f64,
    /// Which joints are annotated valid ([`ValidityRule`]).
    pub validity: ValidityRule,
}

/// The annotation rule of a generated benchmark (`synth --validity`; docs/synthetic.md).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ValidityRule {
    /// A joint is valid where the ego image shows it (AssemblyHands' per-image validity).
    #[default]
    Ego,
    /// A joint is valid where any view (ego or exo) shows it (Ego-Exo4D's multi-view ground
    /// truth): joints the head camera misses keep their true coordinates.
    MultiView,
}

impl ValidityRule {
    /// The flag value: `ego` or `multi-view`.
    pub fn name(self) -> &'static str {
        match self {
            ValidityRule::Ego => "ego",
            ValidityRule::MultiView => "multi-view",
        }
    }
}

impl std::str::FromStr for ValidityRule {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "ego" => Ok(ValidityRule::Ego),
            "multi-view" => Ok(ValidityRule::MultiView),
            _ => Err(format!("unknown validity rule `{s}` (ego, multi-view)")),
        }
    }
}

impl Default for SynthConfig {
    fn default() -> Self {
        SynthConfig {
            episodes: 48,
            seed: 0,
            image_size: 96,
            fps: 15.0,
            exo_views: 1,
            ego_fov_deg: 50.0,
            validity: ValidityRule::Ego,
        }
    }
}

/// Visibility statistics of a generated benchmark: the measured premise.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Summary {
    /// Episodes per split `(name, episodes, frames)`.
    pub splits: Vec<(String, usize, usize)>,
    /// Instruction segments.
    pub segments: usize,
    /// Share of instruction starts whose target object is outside the ego view.
    pub target_out_ego_at_start: f64,
    /// The same for the (first) exo view.
    pub target_out_exo_at_start: f64,
    /// Share of instruction frames whose target object is outside the ego view.
    pub target_out_ego: f64,
    /// The same for the (first) exo view.
    pub target_out_exo: f64,
    /// Share of frames in which the ego camera sees no joint of the right hand.
    pub right_absent: f64,
    /// The same for the left hand.
    pub left_absent: f64,
    /// Share of invalid joints over all frames (the annotation rule's).
    pub invalid_joints: f64,
    /// Share of joints over all frames that are valid but not seen by the ego camera (0 under
    /// the `ego` rule).
    pub valid_unseen_joints: f64,
}

impl std::fmt::Display for Summary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for (name, e, n) in &self.splits {
            writeln!(f, "  {name:<5} {e:>4} episodes {n:>7} frames")?;
        }
        let pct = |x: f64| format!("{:5.1}%", 100.0 * x);
        writeln!(f, "  instruction segments: {}", self.segments)?;
        writeln!(f, "  target object outside the view        ego     exo")?;
        writeln!(
            f,
            "    when the instruction starts       {}  {}",
            pct(self.target_out_ego_at_start),
            pct(self.target_out_exo_at_start)
        )?;
        writeln!(
            f,
            "    over instruction frames           {}  {}",
            pct(self.target_out_ego),
            pct(self.target_out_exo)
        )?;
        writeln!(f, "  right hand absent from the ego view   {}", pct(self.right_absent))?;
        writeln!(f, "  left hand absent from the ego view    {}", pct(self.left_absent))?;
        writeln!(f, "  invalid joints (annotation)           {}", pct(self.invalid_joints))?;
        write!(f, "  valid joints the ego camera misses    {}", pct(self.valid_unseen_joints))
    }
}

#[derive(Debug, Default, Clone, Copy)]
struct Counts {
    starts: usize,
    start_out_ego: usize,
    start_out_exo: usize,
    seg_frames: usize,
    out_ego: usize,
    out_exo: usize,
    frames: usize,
    right_absent: usize,
    left_absent: usize,
    invalid: usize,
    valid_unseen: usize,
}

impl Counts {
    fn add(&mut self, o: &Counts) {
        self.starts += o.starts;
        self.start_out_ego += o.start_out_ego;
        self.start_out_exo += o.start_out_exo;
        self.seg_frames += o.seg_frames;
        self.out_ego += o.out_ego;
        self.out_exo += o.out_exo;
        self.frames += o.frames;
        self.right_absent += o.right_absent;
        self.left_absent += o.left_absent;
        self.invalid += o.invalid;
        self.valid_unseen += o.valid_unseen;
    }
}

/// Colours of the drawn joints (unshaded, so a joint's pixel is recognisable): right, left.
pub const JOINT_RGB: [[u8; 3]; 2] = [[255, 64, 32], [32, 128, 255]];
const BONE_RGB: [[u8; 3]; 2] = [[232, 182, 150], [208, 168, 140]];

/// The static exo cameras: world→camera poses, framed on the hands' workspace (the table's area
/// the objects and hands use) so that a hand covers about 12–16 px of a 64 px frame: the first
/// faces the person across the table, the second looks from their left.
pub fn exo_poses(n: usize) -> Vec<Rigid> {
    let up = [0.0, 0.0, 1.0];
    let all = [
        Rigid::look_at([0.0, 420.0, 680.0], [0.0, -110.0, 50.0], up),
        Rigid::look_at([-620.0, -60.0, 600.0], [0.0, -80.0, 50.0], up),
    ];
    all.into_iter().take(n).collect()
}

/// Horizontal field of view of the exo cameras, degrees.
pub const EXO_FOV_DEG: f64 = 56.0;

/// The exo intrinsics for an image size.
pub fn exo_intrinsics(size: u32) -> Intrinsics {
    Intrinsics::from_fov(size, size, EXO_FOV_DEG)
}

/// Draws the scene at time `t` into a canvas: table, objects, and (optionally) both hands.
/// Returns the object-only depth buffer taken before the hands are drawn.
fn draw_scene(c: &mut Canvas, script: &Script, t: f64, hands_world: &[[Vec3; 21]; 2]) -> Vec<f32> {
    // Table: a tiled grid (texture gives the encoders ego-motion cues).
    let (nx, ny) = (8, 6);
    let (y0, y1) = (-TABLE_Y_NEAR, TABLE_Y_FAR);
    for i in 0..nx {
        for j in 0..ny {
            let xa = -TABLE_X + 2.0 * TABLE_X * i as f64 / nx as f64;
            let xb = -TABLE_X + 2.0 * TABLE_X * (i + 1) as f64 / nx as f64;
            let ya = y0 + (y1 - y0) * j as f64 / ny as f64;
            let yb = y0 + (y1 - y0) * (j + 1) as f64 / ny as f64;
            let rgb = if (i + j) % 2 == 0 { [156, 116, 78] } else { [138, 100, 66] };
            c.quad([xa, ya, 0.0], [xb, ya, 0.0], [xb, yb, 0.0], [xa, yb, 0.0], rgb);
        }
    }
    for o in &script.objects {
        let s = o.track.at(t);
        draw_object(c, o.shape, o.colour.1, o.size, s.pos, s.yaw);
    }
    let depth = c.depth.clone();
    for (h, joints) in hands_world.iter().enumerate() {
        for j in 0..21 {
            if let Some(p) = hands::joints::hand_parent(j) {
                c.segment(joints[j], joints[p], 6.0, BONE_RGB[h]);
            }
        }
        for p in joints {
            // Joint markers sit in front of the hand's own bones (lifted 40 mm towards the camera).
            c.disc(*p, 4.0, 40.0, JOINT_RGB[h]);
        }
    }
    depth
}

fn draw_object(c: &mut Canvas, shape: Shape, rgb: [u8; 3], size: f64, pos: Vec3, yaw: f64) {
    let r = axis_angle([0.0, 0.0, 1.0], yaw);
    let at = |l: Vec3| add(pos, mat_vec(&r, l));
    let h = size * 0.5;
    match shape {
        Shape::Cube => {
            let v: Vec<Vec3> = (0..8)
                .map(|i| {
                    at([
                        if i & 1 == 0 { -h } else { h },
                        if i & 2 == 0 { -h } else { h },
                        if i & 4 == 0 { -h } else { h },
                    ])
                })
                .collect();
            for f in [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]] {
                c.quad(v[f[0]], v[f[1]], v[f[2]], v[f[3]], rgb);
            }
        }
        Shape::Cylinder => {
            let n = 12;
            let ring = |z: f64| -> Vec<Vec3> {
                (0..n)
                    .map(|i| {
                        let a = std::f64::consts::TAU * i as f64 / n as f64;
                        at([h * a.cos(), h * a.sin(), z])
                    })
                    .collect()
            };
            let (lo, hi) = (ring(-h), ring(h));
            for i in 0..n {
                let k = (i + 1) % n;
                c.quad(lo[i], lo[k], hi[k], hi[i], rgb);
                c.triangle(at([0.0, 0.0, h]), hi[i], hi[k], rgb);
            }
        }
        Shape::Ball => {
            let (nl, nm) = (6, 10);
            let p = |i: usize, j: usize| {
                let th = std::f64::consts::PI * i as f64 / nl as f64;
                let ph = std::f64::consts::TAU * j as f64 / nm as f64;
                at([h * th.sin() * ph.cos(), h * th.sin() * ph.sin(), h * th.cos()])
            };
            for i in 0..nl {
                for j in 0..nm {
                    c.quad(p(i, j), p(i + 1, j), p(i + 1, j + 1), p(i, j + 1), rgb);
                }
            }
        }
    }
}

/// One generated episode before it is written.
struct Generated {
    meta: EpisodeMeta,
    poses: Vec<Pose>,
    valid: Vec<Validity>,
    ego_visible: Vec<Validity>,
    extrinsics: Vec<Rigid>,
    ego_frames: Vec<RgbImage>,
    exo_frames: Vec<Vec<RgbImage>>,
    counts: Counts,
}

fn split_of(i: usize, n: usize) -> &'static str {
    let (n_val, n_test) = if n >= 3 {
        (((n as f64) * 0.15).round().max(1.0) as usize, ((n as f64) * 0.15).round().max(1.0) as usize)
    } else {
        (0, 0)
    };
    if i < n - n_val - n_test {
        "train"
    } else if i < n - n_test {
        "val"
    } else {
        "test"
    }
}

/// The random draws that shape an episode beyond its script: hand size and finger proportions,
/// wrist tremor, head sway and shake, the head's rest position, the gaze lag and the annotation
/// gaps. [`Rig::draw`] takes them from the episode's stream right after the script, in a fixed
/// order (the order is part of the output: the same seed gives the same bytes).
struct Rig {
    shape: HandShape,
    jitter: [[f64; 5]; 2],
    tremor: Vec<Smooth>,
    sway: Vec<Smooth>,
    shake: Vec<Smooth>,
    head0: Vec3,
    lag: f64,
    /// Annotation gaps: (hand, first frame, length).
    gaps: Vec<(usize, usize, usize)>,
}

impl Rig {
    /// Draws the rig of an episode of `n` frames.
    fn draw(rng: &mut SplitMix64, n: usize) -> Self {
        let shape = HandShape { scale: rng.range(0.9, 1.1) };
        let jitter: [[f64; 5]; 2] = std::array::from_fn(|_| std::array::from_fn(|_| rng.range(0.85, 1.15)));
        let tremor: Vec<Smooth> = (0..6).map(|_| Smooth::new(rng, 3, 0.5, 2.5)).collect();
        let sway: Vec<Smooth> = (0..3).map(|_| Smooth::new(rng, 3, 0.1, 0.6)).collect();
        let shake: Vec<Smooth> = (0..3).map(|_| Smooth::new(rng, 4, 2.0, 6.0)).collect();
        let head0 = [rng.range(-25.0, 25.0), rng.range(-420.0, -380.0), rng.range(380.0, 430.0)];
        let lag = rng.range(0.45, 0.8);
        let gaps: Vec<(usize, usize, usize)> =
            (0..rng.below(3)).map(|_| (rng.below(2), rng.below(n.max(1)), 3 + rng.below(6))).collect();
        Rig { shape, jitter, tremor, sway, shake, head0, lag, gaps }
    }

    /// World positions of both hands' joints at time `t`: the scripted motion plus wrist tremor.
    fn hands_at(&self, script: &Script, t: f64) -> [[Vec3; 21]; 2] {
        let tremor = &self.tremor;
        std::array::from_fn(|h| {
            let hand = if h == 0 { Hand::Right } else { Hand::Left };
            let mut p = script.hands[h].at(t);
            p.wrist = add(
                p.wrist,
                [3.0 * tremor[3 * h].at(t), 3.0 * tremor[3 * h + 1].at(t), 2.0 * tremor[3 * h + 2].at(t)],
            );
            joints(hand, &self.shape, &p, &self.jitter[h])
        })
    }

    /// The ego camera (world → camera) at time `t`: the head sways around its rest position and
    /// looks at the gaze point, which follows the grip point of the hands the current
    /// instruction uses with a lag (`gaze` carries it from frame to frame, `dt` apart); a small
    /// head shake rotates the view on top.
    fn ego_camera(&self, script: &Script, t: f64, dt: f64, gaze: &mut Option<Vec3>) -> Rigid {
        let (sway, shake) = (&self.sway, &self.shake);
        // Attention point: the grip point of the hands the current instruction uses.
        let seg = script.segments.iter().rposition(|s| s.start <= t).unwrap_or(0);
        let active: Vec<usize> = match script.segments[seg].hands {
            Hands::One(Hand::Right) => vec![0],
            Hands::One(Hand::Left) => vec![1],
            Hands::Both => vec![0, 1],
        };
        let mut att = [0.0; 3];
        for &h in &active {
            let hand = if h == 0 { Hand::Right } else { Hand::Left };
            att = add(
                att,
                scale(hand::to_world(hand, &script.hands[h].at(t), hand::GRIP), 1.0 / active.len() as f64),
            );
        }
        let gz = match *gaze {
            None => att,
            Some(prev) => add(prev, scale(hands::camera::sub(att, prev), 1.0 - (-dt / self.lag).exp())),
        };
        *gaze = Some(gz);
        let head = add(
            self.head0,
            [15.0 * sway[0].at(t) + 0.08 * gz[0], 12.0 * sway[1].at(t), 10.0 * sway[2].at(t)],
        );
        let look = Rigid::look_at(head, gz, [0.0, 0.0, 1.0]);
        let deg = 1.0f64.to_radians();
        let s = mat_mul(
            &axis_angle([1.0, 0.0, 0.0], deg * shake[0].at(t)),
            &mat_mul(
                &axis_angle([0.0, 1.0, 0.0], deg * shake[1].at(t)),
                &axis_angle([0.0, 0.0, 1.0], 0.6 * deg * shake[2].at(t)),
            ),
        );
        Rigid { r: mat_mul(&s, &look.r), t: mat_vec(&s, look.t) }
    }

    /// The annotation of frame `f` under the validity rule of the module docs: each joint in the
    /// ego camera; ego-visible iff in front of it, inside the image and not behind the table or
    /// an object (`scene_depth`, 15 mm margin); valid iff ego-visible (`ValidityRule::Ego`) or
    /// visible the same way in the ego view or any exo view (`views`: each exo camera with its
    /// object-only depth; `ValidityRule::MultiView`); a hand with fewer than 4 valid joints, or
    /// inside an annotation gap, is absent; invalid joints are stored as zeros.
    #[allow(clippy::too_many_arguments)]
    fn annotate(
        &self,
        f: usize,
        rule: ValidityRule,
        ego: &Rigid,
        ego_k: &Intrinsics,
        hands_world: &[[Vec3; 21]; 2],
        scene_depth: &[f32],
        views: &[(Rigid, Intrinsics, Vec<f32>)],
    ) -> (Pose, Validity, Validity) {
        let mut pose: Pose = [[0.0; 3]; NUM_JOINTS];
        let mut valid: Validity = [false; NUM_JOINTS];
        let mut ego_visible: Validity = [false; NUM_JOINTS];
        for h in 0..2 {
            let mut count = 0;
            for (j, world) in hands_world[h].iter().enumerate() {
                let q = ego.apply(*world);
                let k = h * 21 + j;
                pose[k] = q.map(|x| x as f32);
                ego_visible[k] = visible_in(q, ego_k, scene_depth);
                valid[k] = match rule {
                    ValidityRule::Ego => ego_visible[k],
                    ValidityRule::MultiView => {
                        ego_visible[k]
                            || views.iter().any(|(cam, k, depth)| visible_in(cam.apply(*world), k, depth))
                    }
                };
                count += valid[k] as usize;
            }
            let gap = self.gaps.iter().any(|&(gh, s, l)| gh == h && f >= s && f < s + l);
            if count < 4 || gap {
                valid[h * 21..h * 21 + 21].iter_mut().for_each(|v| *v = false);
            }
        }
        for (k, v) in valid.iter().enumerate() {
            if !v {
                pose[k] = [0.0; 3];
            }
        }
        (pose, valid, ego_visible)
    }
}

/// Whether a point `q` in a camera's frame is seen by it: in front, inside the image and not
/// hidden behind the table or an object (the object-only `depth` of that view, 15 mm margin).
fn visible_in(q: Vec3, k: &Intrinsics, depth: &[f32]) -> bool {
    q[2] > NEAR && k.sees(q) && {
        let [u, v] = k.project(q).unwrap_or([-1.0, -1.0]);
        let i = (v.floor() as u32 * k.width + u.floor() as u32) as usize;
        depth[i] as f64 > q[2] - 15.0
    }
}

/// The episode's metadata before its instructions: cameras and frame counts.
fn episode_meta(
    cfg: &SynthConfig,
    id: String,
    n: usize,
    ego_k: Intrinsics,
    exo_k: Intrinsics,
    exo: &[Rigid],
) -> EpisodeMeta {
    EpisodeMeta {
        id,
        fps: cfg.fps,
        num_frames: n,
        ego: EgoCamera { frames: "ego".into(), ext: "png".into(), intrinsics: ego_k },
        exo: exo
            .iter()
            .enumerate()
            .map(|(v, pose)| ExoCamera {
                name: format!("exo{v}"),
                frames: format!("exo{v}"),
                ext: "png".into(),
                num_frames: n,
                intrinsics: Some(exo_k),
                extrinsic: Some(pose.to_3x4()),
                alignment: Alignment::Identity,
            })
            .collect(),
        instructions: Vec::new(),
    }
}

/// Instruction frame ranges of an episode of `n` frames: a segment covers the frames whose time
/// lies in [start, end]. Returns the instructions and, per segment, (first frame, last frame,
/// target object).
fn instruction_frames(script: &Script, fps: f64, n: usize) -> (Vec<Instruction>, Vec<(usize, usize, usize)>) {
    let mut instructions = Vec::new();
    let mut seg_frames = Vec::new();
    for (i, s) in script.segments.iter().enumerate() {
        let start = ((s.start * fps).ceil() as usize).min(n - 1);
        let next = script.segments.get(i + 1).map(|x| ((x.start * fps).ceil() as usize).min(n));
        let end = next.map(|x| x.saturating_sub(1)).unwrap_or(n - 1).max(start);
        instructions.push(Instruction { text: s.text.clone(), start, end });
        seg_frames.push((start, end, s.target));
    }
    (instructions, seg_frames)
}

impl Counts {
    /// Counts frame `f` at time `t`: absent hands, invalid joints and, inside an instruction
    /// segment, whether its target object is outside the ego and the (first) exo view.
    #[allow(clippy::too_many_arguments)]
    fn count_frame(
        &mut self,
        f: usize,
        t: f64,
        valid: &Validity,
        visible: &Validity,
        seg_frames: &[(usize, usize, usize)],
        script: &Script,
        ego: &Rigid,
        ego_k: &Intrinsics,
        exo: &[Rigid],
        exo_k: &Intrinsics,
    ) {
        let c = self;
        c.frames += 1;
        c.right_absent += visible[..21].iter().all(|v| !v) as usize;
        c.left_absent += visible[21..].iter().all(|v| !v) as usize;
        c.invalid += valid.iter().filter(|v| !**v).count();
        c.valid_unseen += valid.iter().zip(visible).filter(|(v, s)| **v && !**s).count();
        if let Some(&(start, _, target)) = seg_frames.iter().rev().find(|(s, e, _)| *s <= f && f <= *e) {
            let centre = script.objects[target].track.at(t).pos;
            let out_ego = !ego_k.sees(ego.apply(centre));
            let out_exo = exo.first().is_some_and(|x| !exo_k.sees(x.apply(centre)));
            c.seg_frames += 1;
            c.out_ego += out_ego as usize;
            c.out_exo += out_exo as usize;
            if f == start {
                c.starts += 1;
                c.start_out_ego += out_ego as usize;
                c.start_out_exo += out_exo as usize;
            }
        }
    }
}

/// Generates episode `index` of the benchmark `cfg`: draws its script and rig from the episode's
/// own random stream, then renders, annotates and counts every frame.
fn generate_episode(cfg: &SynthConfig, index: usize) -> Generated {
    let mut rng = SplitMix64::substream(cfg.seed, index as u64);
    let script = script::make_script(&mut rng);
    let id = format!("ep{index:04}");
    let n = (script.duration * cfg.fps).ceil() as usize + 1;
    let rig = Rig::draw(&mut rng, n);
    let ego_k = Intrinsics::from_fov(cfg.image_size, cfg.image_size, cfg.ego_fov_deg);
    let exo_k = exo_intrinsics(cfg.image_size);
    let exo = exo_poses(cfg.exo_views);

    let dt = 1.0 / cfg.fps;
    let mut gaze: Option<Vec3> = None;
    let (instructions, seg_frames) = instruction_frames(&script, cfg.fps, n);
    let mut g = Generated {
        meta: EpisodeMeta { instructions, ..episode_meta(cfg, id, n, ego_k, exo_k, &exo) },
        poses: Vec::with_capacity(n),
        valid: Vec::with_capacity(n),
        ego_visible: Vec::with_capacity(n),
        extrinsics: Vec::with_capacity(n),
        ego_frames: Vec::with_capacity(n),
        exo_frames: vec![Vec::with_capacity(n); exo.len()],
        counts: Counts::default(),
    };
    for f in 0..n {
        let t = f as f64 * dt;
        let hands_world = rig.hands_at(&script, t);
        let ego = rig.ego_camera(&script, t, dt, &mut gaze);

        let mut canvas = Canvas::new(ego_k, ego);
        let scene_depth = draw_scene(&mut canvas, &script, t, &hands_world);
        let mut views = Vec::with_capacity(exo.len());
        for (v, pose) in exo.iter().enumerate() {
            let mut exo_canvas = Canvas::new(exo_k, *pose);
            let depth = draw_scene(&mut exo_canvas, &script, t, &hands_world);
            g.exo_frames[v].push(exo_canvas.image);
            views.push((*pose, exo_k, depth));
        }
        let (pose, valid, visible) =
            rig.annotate(f, cfg.validity, &ego, &ego_k, &hands_world, &scene_depth, &views);
        g.counts.count_frame(f, t, &valid, &visible, &seg_frames, &script, &ego, &ego_k, &exo, &exo_k);
        g.poses.push(pose);
        g.valid.push(valid);
        g.ego_visible.push(visible);
        g.extrinsics.push(ego);
        g.ego_frames.push(canvas.image);
    }
    g
}

fn write_generated(dir: &Path, g: &Generated) -> Result<()> {
    std::fs::create_dir_all(dir.join("ego")).map_err(|e| DatasetError::io(dir, e))?;
    for (t, img) in g.ego_frames.iter().enumerate() {
        write_png(&frame_path(dir, "ego", t, "png"), img)?;
    }
    for (v, frames) in g.exo_frames.iter().enumerate() {
        let name = format!("exo{v}");
        std::fs::create_dir_all(dir.join(&name)).map_err(|e| DatasetError::io(dir, e))?;
        for (t, img) in frames.iter().enumerate() {
            write_png(&frame_path(dir, &name, t, "png"), img)?;
        }
    }
    let arrays = EpisodeArrays {
        poses: &g.poses,
        valid: &g.valid,
        ego_visible: Some(&g.ego_visible),
        ego_extrinsics: &g.extrinsics,
    };
    write_episode(dir, &g.meta, arrays)
}

/// One generated episode: its index, its number of frames and its counts.
type EpisodeStats = (usize, usize, Counts);

/// Writes every episode and the manifest of the benchmark `cfg` into `dir`; returns the manifest
/// and the episodes in index order.
fn build_benchmark(
    dir: &Path,
    cfg: &SynthConfig,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<(Manifest, Vec<EpisodeStats>)> {
    std::fs::create_dir_all(dir.join("episodes")).map_err(|e| DatasetError::io(dir, e))?;

    let workers = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1).min(cfg.episodes);
    let next = std::sync::atomic::AtomicUsize::new(0);
    let done = std::sync::atomic::AtomicUsize::new(0);
    let results: Vec<Result<Vec<EpisodeStats>>> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..workers)
            .map(|_| {
                s.spawn(|| {
                    let mut mine = Vec::new();
                    loop {
                        let i = next.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                        if i >= cfg.episodes {
                            return Ok(mine);
                        }
                        let g = generate_episode(cfg, i);
                        write_generated(&dir.join("episodes").join(&g.meta.id), &g)?;
                        mine.push((i, g.meta.num_frames, g.counts));
                        let d = done.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1;
                        progress(d, cfg.episodes);
                    }
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().expect("synth worker panicked")).collect()
    });
    let mut per: Vec<EpisodeStats> = Vec::new();
    for r in results {
        per.extend(r?);
    }
    per.sort_by_key(|x| x.0);
    let entries: Vec<EpisodeEntry> = per
        .iter()
        .map(|&(i, n, _)| EpisodeEntry {
            id: format!("ep{i:04}"),
            split: split_of(i, cfg.episodes).into(),
            num_frames: n,
        })
        .collect();
    let source = serde_json::json!({
        "generator": "exo2egopose synth",
        "generator_version": 2,
        "seed": cfg.seed,
        "episodes": cfg.episodes,
        "image_size": cfg.image_size,
        "exo_views": cfg.exo_views,
        "ego_fov_deg": cfg.ego_fov_deg,
        "validity": cfg.validity.name(),
    });
    let manifest = make_manifest("synthetic", cfg.fps, entries, source);
    write_manifest(dir, &manifest)?;
    Ok((manifest, per))
}

/// Generates the benchmark into `out`, which must not exist or be empty. Output is built in a
/// temporary sibling directory ([`util::fsio::temp_sibling`]) and swapped into place when
/// complete ([`util::fsio::replace_dir`]), so an interrupted run leaves no half-written
/// benchmark. `progress` is called after each episode with (done, total).
pub fn generate(out: &Path, cfg: &SynthConfig, progress: &(dyn Fn(usize, usize) + Sync)) -> Result<Summary> {
    if cfg.episodes == 0 {
        return Err(DatasetError::new(out, "--episodes must be at least 1").field("episodes"));
    }
    if !(16..=1024).contains(&cfg.image_size) {
        return Err(DatasetError::new(out, "--image-size must be within 16..=1024").field("image_size"));
    }
    if !(cfg.fps.is_finite() && cfg.fps >= 1.0 && cfg.fps <= 120.0) {
        return Err(DatasetError::new(out, "--fps must be within 1..=120").field("fps"));
    }
    if !(1..=2).contains(&cfg.exo_views) {
        return Err(DatasetError::new(out, "exo views must be 1 or 2").field("exo_views"));
    }
    if out.exists() && std::fs::read_dir(out).map_err(|e| DatasetError::io(out, e))?.next().is_some() {
        return Err(DatasetError::new(out, "output directory exists and is not empty; choose another --out"));
    }
    let staged = temp_sibling(out);
    let built = build_benchmark(&staged, cfg, progress)
        .and_then(|b| replace_dir(&staged, out).map(|()| b).map_err(|e| DatasetError::io(out, e)));
    if built.is_err() {
        let _ = std::fs::remove_dir_all(&staged);
    }
    let (manifest, per) = built?;

    let mut total = Counts::default();
    per.iter().for_each(|(_, _, c)| total.add(c));
    let ratio = |a: usize, b: usize| if b == 0 { 0.0 } else { a as f64 / b as f64 };
    Ok(Summary {
        splits: manifest
            .splits
            .iter()
            .map(|(k, ids)| {
                let frames =
                    manifest.episodes.iter().filter(|e| ids.contains(&e.id)).map(|e| e.num_frames).sum();
                (k.clone(), ids.len(), frames)
            })
            .collect(),
        segments: total.starts,
        target_out_ego_at_start: ratio(total.start_out_ego, total.starts),
        target_out_exo_at_start: ratio(total.start_out_exo, total.starts),
        target_out_ego: ratio(total.out_ego, total.seg_frames),
        target_out_exo: ratio(total.out_exo, total.seg_frames),
        right_absent: ratio(total.right_absent, total.frames),
        left_absent: ratio(total.left_absent, total.frames),
        invalid_joints: ratio(total.invalid, total.frames * NUM_JOINTS),
        valid_unseen_joints: ratio(total.valid_unseen, total.frames * NUM_JOINTS),
    })
}
