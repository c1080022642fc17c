//! Scripted two-hand actions for the synthetic benchmark: a small grammar (reach, grasp, lift,
//! move, place, push, rotate, release; right / left / both hands; objects with colour and shape)
//! that yields both the keyframed motion and the instruction text.
//!
//! Motion is keyframed and interpolated with the minimum-jerk profile (Flash & Hogan 1985), the
//! standard model of smooth human reaching; durations, rest poses, grasp apertures and hand sizes
//! vary per episode.

use super::hand::{GRIP, HandPose, to_world};
use hands::Hand;
use hands::camera::{Vec3, add, norm, scale, sub};
use util::rng::SplitMix64;

/// Object shapes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Shape {
    /// A cube.
    Cube,
    /// A sphere.
    Ball,
    /// An upright cylinder.
    Cylinder,
}

impl Shape {
    /// The word used in instructions.
    pub fn word(self) -> &'static str {
        match self {
            Shape::Cube => "cube",
            Shape::Ball => "ball",
            Shape::Cylinder => "cylinder",
        }
    }
}

/// Object colours: name and RGB.
pub const COLOURS: [(&str, [u8; 3]); 6] = [
    ("red", [200, 40, 40]),
    ("green", [40, 170, 60]),
    ("blue", [40, 70, 210]),
    ("yellow", [225, 205, 40]),
    ("purple", [140, 60, 180]),
    ("orange", [235, 130, 30]),
];

/// Pose of an object: centre (world mm) and rotation about the vertical.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObjState {
    /// Centre, world mm.
    pub pos: Vec3,
    /// Yaw, radians.
    pub yaw: f64,
}

/// Linear interpolation of a state.
pub trait Lerp: Copy {
    /// `self + (other − self) · s`.
    fn lerp(&self, other: &Self, s: f64) -> Self;
}

fn lerp3(a: Vec3, b: Vec3, s: f64) -> Vec3 {
    add(a, scale(sub(b, a), s))
}

impl Lerp for HandPose {
    fn lerp(&self, o: &Self, s: f64) -> Self {
        HandPose {
            wrist: lerp3(self.wrist, o.wrist, s),
            yaw: self.yaw + (o.yaw - self.yaw) * s,
            pitch: self.pitch + (o.pitch - self.pitch) * s,
            roll: self.roll + (o.roll - self.roll) * s,
            flex: self.flex + (o.flex - self.flex) * s,
        }
    }
}

impl Lerp for ObjState {
    fn lerp(&self, o: &Self, s: f64) -> Self {
        ObjState { pos: lerp3(self.pos, o.pos, s), yaw: self.yaw + (o.yaw - self.yaw) * s }
    }
}

/// Keyframes in time with minimum-jerk interpolation; holds the first/last state outside.
#[derive(Debug, Clone)]
pub struct Track<T> {
    keys: Vec<(f64, T)>,
}

impl<T: Lerp> Track<T> {
    fn new(first: T) -> Self {
        Track { keys: vec![(0.0, first)] }
    }

    /// The last keyed state.
    pub fn last(&self) -> T {
        self.keys[self.keys.len() - 1].1
    }

    fn last_time(&self) -> f64 {
        self.keys[self.keys.len() - 1].0
    }

    fn push(&mut self, t: f64, s: T) {
        self.keys.push((t, s));
    }

    /// The state at time `t` seconds.
    pub fn at(&self, t: f64) -> T {
        let i = self.keys.partition_point(|(k, _)| *k <= t);
        if i == 0 {
            return self.keys[0].1;
        }
        if i == self.keys.len() {
            return self.last();
        }
        let (t0, a) = self.keys[i - 1];
        let (t1, b) = self.keys[i];
        let x = ((t - t0) / (t1 - t0)).clamp(0.0, 1.0);
        a.lerp(&b, x * x * x * (10.0 - 15.0 * x + 6.0 * x * x))
    }
}

/// An object of the scene.
#[derive(Debug, Clone)]
pub struct Object {
    /// Shape.
    pub shape: Shape,
    /// Colour name and RGB.
    pub colour: (&'static str, [u8; 3]),
    /// Edge length / diameter, mm.
    pub size: f64,
    /// Its motion.
    pub track: Track<ObjState>,
}

impl Object {
    /// `"the red cube"`.
    pub fn phrase(&self) -> String {
        format!("the {} {}", self.colour.0, self.shape.word())
    }
}

/// Which hands an action uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Hands {
    /// One hand.
    One(Hand),
    /// Both hands.
    Both,
}

impl Hands {
    fn list(self) -> Vec<Hand> {
        match self {
            Hands::One(h) => vec![h],
            Hands::Both => vec![Hand::Right, Hand::Left],
        }
    }
    fn words(self) -> String {
        match self {
            Hands::One(h) => format!("with the {} hand", h.name()),
            Hands::Both => "with both hands".to_string(),
        }
    }
}

/// One instruction segment of the script.
#[derive(Debug, Clone)]
pub struct Segment {
    /// Instruction text.
    pub text: String,
    /// Start time, s.
    pub start: f64,
    /// End time, s.
    pub end: f64,
    /// Index of the object the instruction names.
    pub target: usize,
    /// The hands it uses.
    pub hands: Hands,
}

/// A whole scripted episode: objects, the two hands' motion and the instruction segments.
#[derive(Debug, Clone)]
pub struct Script {
    /// Objects.
    pub objects: Vec<Object>,
    /// Hand motion, `[right, left]`.
    pub hands: [Track<HandPose>; 2],
    /// Instruction segments in time order.
    pub segments: Vec<Segment>,
    /// Duration, s.
    pub duration: f64,
}

/// Table half-extent along x, mm.
pub const TABLE_X: f64 = 420.0;
/// Table extent along y, mm: from `-TABLE_Y_NEAR` (the person's side) to `TABLE_Y_FAR`.
pub const TABLE_Y_NEAR: f64 = 320.0;
/// See [`TABLE_Y_NEAR`].
pub const TABLE_Y_FAR: f64 = 320.0;

fn hi(h: Hand) -> usize {
    match h {
        Hand::Right => 0,
        Hand::Left => 1,
    }
}

fn side(h: Hand) -> f64 {
    match h {
        Hand::Right => 1.0,
        Hand::Left => -1.0,
    }
}

struct Builder<'r> {
    rng: &'r mut SplitMix64,
    t: f64,
    speed: f64,
    hands: [Track<HandPose>; 2],
    rest: [HandPose; 2],
    objects: Vec<Object>,
    held: Option<(Hands, usize)>,
}

impl Builder<'_> {
    fn dur(&mut self, base: f64) -> f64 {
        base * self.speed * self.rng.range(0.85, 1.15)
    }

    /// Moves the given hands (and objects) to new states over `base` seconds.
    fn go(&mut self, base: f64, hands: &[(Hand, HandPose)], objs: &[(usize, ObjState)]) {
        let d = self.dur(base);
        for (h, p) in hands {
            let tr = &mut self.hands[hi(*h)];
            if tr.last_time() < self.t {
                let cur = tr.last();
                tr.push(self.t, cur);
            }
            tr.push(self.t + d, *p);
        }
        for (o, s) in objs {
            let tr = &mut self.objects[*o].track;
            if tr.last_time() < self.t {
                let cur = tr.last();
                tr.push(self.t, cur);
            }
            tr.push(self.t + d, *s);
        }
        self.t += d;
    }

    fn pause(&mut self, base: f64) {
        self.t += self.dur(base);
    }

    fn hand(&self, h: Hand) -> HandPose {
        self.hands[hi(h)].last()
    }

    fn obj(&self, o: usize) -> ObjState {
        self.objects[o].track.last()
    }

    /// The wrist pose that puts the grip point of hand `h` at `target` with the given heading.
    fn grip_pose(&self, h: Hand, target: Vec3, yaw: f64, pitch: f64, roll: f64, flex: f64) -> HandPose {
        let p = HandPose { wrist: [0.0; 3], yaw, pitch, roll, flex };
        let g = to_world(h, &p, GRIP);
        HandPose { wrist: sub(target, g), ..p }
    }

    fn heading(&self, h: Hand, target: Vec3) -> f64 {
        let shoulder = [side(h) * 170.0, -440.0, 0.0];
        (target[1] - shoulder[1]).atan2(target[0] - shoulder[0])
    }

    /// Grasp poses of hand `h` on object `o`: (pre-grasp above, open at the object, closed).
    fn grasp_poses(&mut self, h: Hand, o: usize, both: bool) -> (HandPose, HandPose, HandPose) {
        let ob = self.obj(o);
        let size = self.objects[o].size;
        let (target, yaw, roll) = if both {
            let t = add(ob.pos, [side(h) * (size * 0.5 + 28.0), 0.0, 0.0]);
            (t, self.heading(h, ob.pos), -side(h) * 0.9)
        } else {
            (ob.pos, self.heading(h, ob.pos), self.rng.range(-0.15, 0.35))
        };
        let pitch = self.rng.range(0.35, 0.6);
        let closed_flex = (0.95 - size / 160.0).clamp(0.35, 0.8);
        let open = self.grip_pose(h, target, yaw, pitch, roll, 0.12);
        let closed = HandPose { flex: closed_flex, ..open };
        let back = [-yaw.cos() * 40.0, -yaw.sin() * 40.0, 80.0];
        let pre = HandPose { wrist: add(open.wrist, back), flex: 0.15, ..open };
        (pre, open, closed)
    }

    fn acquire(&mut self, hands: Hands, o: usize) {
        if self.held.is_some_and(|(_, held)| held == o) {
            return;
        }
        let list = hands.list();
        let both = hands == Hands::Both;
        let poses: Vec<_> = list.iter().map(|&h| (h, self.grasp_poses(h, o, both))).collect();
        let pre: Vec<_> = poses.iter().map(|(h, p)| (*h, p.0)).collect();
        let open: Vec<_> = poses.iter().map(|(h, p)| (*h, p.1)).collect();
        let closed: Vec<_> = poses.iter().map(|(h, p)| (*h, p.2)).collect();
        self.go(1.1, &pre, &[]);
        self.go(0.5, &open, &[]);
        self.go(0.35, &closed, &[]);
        self.held = Some((hands, o));
    }

    /// Translates held hands and object `o` by `d` over `base` seconds.
    fn carry(&mut self, hands: Hands, o: usize, d: Vec3, base: f64) {
        let hs: Vec<_> = hands
            .list()
            .iter()
            .map(|&h| (h, HandPose { wrist: add(self.hand(h).wrist, d), ..self.hand(h) }))
            .collect();
        let ob = self.obj(o);
        self.go(base, &hs, &[(o, ObjState { pos: add(ob.pos, d), ..ob })]);
    }

    fn let_go(&mut self, hands: Hands, to_rest: bool) {
        let open: Vec<_> =
            hands.list().iter().map(|&h| (h, HandPose { flex: 0.12, ..self.hand(h) })).collect();
        self.go(0.3, &open, &[]);
        let away: Vec<_> = hands
            .list()
            .iter()
            .map(|&h| {
                if to_rest {
                    (h, self.rest[hi(h)])
                } else {
                    let p = self.hand(h);
                    let back = [-p.yaw.cos() * 50.0, -p.yaw.sin() * 50.0, 70.0];
                    (h, HandPose { wrist: add(p.wrist, back), flex: 0.2, ..p })
                }
            })
            .collect();
        self.go(if to_rest { 0.9 } else { 0.5 }, &away, &[]);
        self.held = None;
    }

    fn clamp_on_table(&self, o: usize, p: Vec3) -> Vec3 {
        let m = self.objects[o].size;
        [p[0].clamp(-TABLE_X + m, TABLE_X - m), p[1].clamp(-TABLE_Y_NEAR + 120.0, TABLE_Y_FAR - m), p[2]]
    }

    fn lower_to_table(&mut self, hands: Hands, o: usize, base: f64) {
        let ob = self.obj(o);
        let dz = self.objects[o].size * 0.5 - ob.pos[2];
        self.carry(hands, o, [0.0, 0.0, dz], base);
    }
}

const DIRS: [(&str, &str, Vec3); 4] = [
    ("to the left", "left", [-1.0, 0.0, 0.0]),
    ("to the right", "right", [1.0, 0.0, 0.0]),
    ("forward", "front", [0.0, 1.0, 0.0]),
    ("backward", "back", [0.0, -1.0, 0.0]),
];

/// Places 3–5 distinct objects on the table, spread over its whole width.
fn make_objects(rng: &mut SplitMix64) -> Vec<Object> {
    let n = 3 + rng.below(3);
    let mut out: Vec<Object> = Vec::new();
    let shapes = [Shape::Cube, Shape::Ball, Shape::Cylinder];
    let mut attempts = 0;
    while out.len() < n && attempts < 1000 {
        attempts += 1;
        let shape = *rng.pick(&shapes);
        let colour = *rng.pick(&COLOURS);
        if out.iter().any(|o| o.shape == shape && o.colour.0 == colour.0) {
            continue;
        }
        let size = rng.range(40.0, 70.0);
        let pos =
            [rng.range(-TABLE_X + 60.0, TABLE_X - 60.0), rng.range(-120.0, TABLE_Y_FAR - 60.0), size * 0.5];
        if out.iter().any(|o| norm(sub(o.track.last().pos, pos)) < 130.0) {
            continue;
        }
        out.push(Object {
            shape,
            colour,
            size,
            track: Track::new(ObjState { pos, yaw: rng.range(0.0, 1.5) }),
        });
    }
    out
}

/// What one instruction segment did: its text, its target object and the hands it used.
type Action = (String, usize, Hands);

impl Builder<'_> {
    /// The next action with the held object `o`: put it down, move it in a direction, or place
    /// it next to another object (one draw picks which).
    fn continue_held(&mut self, hands: Hands, o: usize) -> Action {
        let phrase = self.objects[o].phrase();
        match self.rng.below(3) {
            0 => {
                self.lower_to_table(hands, o, 0.7);
                self.let_go(hands, true);
                (format!("put down {phrase}"), o, hands)
            }
            1 => {
                let (word, _, d) = *self.rng.pick(&DIRS);
                let ob = self.obj(o);
                let to = self.clamp_on_table(o, add(ob.pos, scale(d, 180.0)));
                let lift = 60.0f64.max(self.objects[o].size * 0.5 + 40.0 - ob.pos[2]);
                self.carry(hands, o, [0.0, 0.0, lift], 0.5);
                let ob = self.obj(o);
                self.carry(hands, o, [to[0] - ob.pos[0], to[1] - ob.pos[1], 0.0], 1.0);
                self.lower_to_table(hands, o, 0.5);
                let to_rest = self.rng.chance(0.5);
                self.let_go(hands, to_rest);
                (format!("move {phrase} {word} {}", hands.words()), o, hands)
            }
            _ => {
                let others: Vec<usize> = (0..self.objects.len()).filter(|&i| i != o).collect();
                let o2 = *self.rng.pick(&others);
                let (ob, ob2) = (self.obj(o), self.obj(o2));
                let away = sub([ob.pos[0], ob.pos[1], 0.0], [ob2.pos[0], ob2.pos[1], 0.0]);
                let gap = 25.0 + 0.5 * (self.objects[o].size + self.objects[o2].size);
                let dir = if norm(away) > 1e-6 { scale(away, 1.0 / norm(away)) } else { [1.0, 0.0, 0.0] };
                let to = self.clamp_on_table(o, add(ob2.pos, scale(dir, gap)));
                let lift = 70.0f64.max(self.objects[o].size * 0.5 + 50.0 - ob.pos[2]);
                self.carry(hands, o, [0.0, 0.0, lift], 0.5);
                let ob = self.obj(o);
                self.carry(hands, o, [to[0] - ob.pos[0], to[1] - ob.pos[1], 0.0], 1.2);
                self.lower_to_table(hands, o, 0.5);
                let to_rest = self.rng.chance(0.5);
                self.let_go(hands, to_rest);
                (format!("place {phrase} next to {}", self.objects[o2].phrase()), o, hands)
            }
        }
    }

    /// A new action with empty hands: draws the object, the hand (usually the one on the
    /// object's side) and the verb — reach (which forces a grasp of the same object next, set in
    /// `forced`), grasp, pick up / lift, push or rotate.
    fn start_action(&mut self, forced: &mut Option<(Hands, usize, &str)>) -> Action {
        let o = self.rng.below(self.objects.len());
        let x = self.obj(o).pos[0];
        let near = if x > 60.0 {
            Hand::Right
        } else if x < -60.0 {
            Hand::Left
        } else if self.rng.chance(0.5) {
            Hand::Right
        } else {
            Hand::Left
        };
        let other = if near == Hand::Right { Hand::Left } else { Hand::Right };
        let one = Hands::One(if self.rng.chance(0.85) { near } else { other });
        let phrase = self.objects[o].phrase();
        let roll = self.rng.f64();
        if roll < 0.12 {
            let Hands::One(h) = one else { unreachable!() };
            let (pre, _, _) = self.grasp_poses(h, o, false);
            self.go(1.2, &[(h, pre)], &[]);
            *forced = Some((one, o, "grasp"));
            (format!("reach for {phrase} {}", one.words()), o, one)
        } else if roll < 0.22 {
            self.acquire(one, o);
            (format!("grasp {phrase} {}", one.words()), o, one)
        } else if roll < 0.50 {
            let hands = if self.rng.chance(0.2) { Hands::Both } else { one };
            self.acquire(hands, o);
            let up = self.rng.range(120.0, 170.0);
            self.carry(hands, o, [0.0, 0.0, up], 0.8);
            let verb = if hands == Hands::Both { "lift" } else { "pick up" };
            (format!("{verb} {phrase} {}", hands.words()), o, hands)
        } else if roll < 0.75 {
            self.push(one, o, &phrase)
        } else {
            self.rotate(one, o, &phrase)
        }
    }

    /// Hand `one` pushes object `o` 150 mm in a drawn direction (left, right or forward), then
    /// backs off and maybe returns to rest.
    fn push(&mut self, one: Hands, o: usize, phrase: &str) -> Action {
        let Hands::One(h) = one else { unreachable!() };
        let (word, _, d) = *self.rng.pick(&DIRS[..3]);
        let ob = self.obj(o);
        let size = self.objects[o].size;
        let contact = add(sub(ob.pos, scale(d, size * 0.5 + 22.0)), [0.0, 0.0, 25.0 - ob.pos[2]]);
        let yaw = d[1].atan2(d[0]);
        let push_pose = self.grip_pose(h, contact, yaw, 0.45, side(h) * 0.2, 0.05);
        let back = [-d[0] * 60.0, -d[1] * 60.0, 60.0];
        self.go(1.2, &[(h, HandPose { wrist: add(push_pose.wrist, back), ..push_pose })], &[]);
        self.go(0.4, &[(h, push_pose)], &[]);
        let to = self.clamp_on_table(o, add(ob.pos, scale(d, 150.0)));
        let dd = sub(to, ob.pos);
        let p = self.hand(h);
        self.go(1.0, &[(h, HandPose { wrist: add(p.wrist, dd), ..p })], &[(o, ObjState { pos: to, ..ob })]);
        let p = self.hand(h);
        self.go(
            0.5,
            &[(h, HandPose { wrist: add(p.wrist, [-d[0] * 50.0, -d[1] * 50.0, 70.0]), flex: 0.2, ..p })],
            &[],
        );
        if self.rng.chance(0.5) {
            self.go(0.9, &[(h, self.rest[hi(h)])], &[]);
        }
        (format!("push {phrase} {word} {}", one.words()), o, one)
    }

    /// Hand `one` grasps object `o`, turns it about the vertical by a drawn angle and lets go.
    fn rotate(&mut self, one: Hands, o: usize, phrase: &str) -> Action {
        self.acquire(one, o);
        let Hands::One(h) = one else { unreachable!() };
        let ang = self.rng.range(0.8, 1.3) * if self.rng.chance(0.5) { 1.0 } else { -1.0 };
        let p = self.hand(h);
        let ob = self.obj(o);
        self.go(
            1.0,
            &[(h, HandPose { roll: p.roll + ang, ..p })],
            &[(o, ObjState { yaw: ob.yaw + ang, ..ob })],
        );
        let to_rest = self.rng.chance(0.5);
        self.let_go(one, to_rest);
        (format!("rotate {phrase} {}", one.words()), o, one)
    }
}

/// Draws a whole episode script: 2–3 instruction segments.
pub fn make_script(rng: &mut SplitMix64) -> Script {
    let objects = make_objects(rng);
    let rest = [Hand::Right, Hand::Left].map(|h| HandPose {
        wrist: [side(h) * rng.range(130.0, 190.0), rng.range(-290.0, -230.0), rng.range(30.0, 45.0)],
        yaw: std::f64::consts::FRAC_PI_2 - side(h) * rng.range(0.15, 0.4),
        pitch: rng.range(0.05, 0.2),
        roll: rng.range(-0.1, 0.1),
        flex: rng.range(0.25, 0.45),
    });
    let speed = rng.range(0.8, 1.25);
    let mut b = Builder {
        rng,
        t: 0.0,
        speed,
        hands: [Track::new(rest[0]), Track::new(rest[1])],
        rest,
        objects,
        held: None,
    };
    let n_segments = 2 + b.rng.below(2);
    let mut segments = Vec::new();
    let mut forced: Option<(Hands, usize, &str)> = None;
    b.pause(0.4);
    for _ in 0..n_segments {
        let start = b.t;
        // The instruction is given; the hands start moving after a short reaction time.
        b.pause(0.35);
        let (text, target, hands) = if let Some((hands, o, verb)) = forced.take() {
            let text = match verb {
                "grasp" => {
                    b.acquire(hands, o);
                    format!("grasp {} {}", b.objects[o].phrase(), hands.words())
                }
                _ => unreachable!("only grasp is forced"),
            };
            (text, o, hands)
        } else if let Some((hands, o)) = b.held {
            // Continue with the held object.
            b.continue_held(hands, o)
        } else {
            b.start_action(&mut forced)
        };
        segments.push(Segment { text, start, end: b.t, target, hands });
    }
    let duration = b.t + 0.4;
    Script { objects: b.objects, hands: b.hands, segments, duration }
}
