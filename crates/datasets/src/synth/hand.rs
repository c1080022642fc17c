//! An articulated hand for the synthetic benchmark: 21 joints from a wrist pose, anatomical bone
//! lengths and per-finger flexion, in the InterHand2.6M joint order (docs/design.md §2).

use hands::camera::{Vec3, add, cross, normalize, scale, sub};
use hands::joints::{Hand, NUM_HAND_JOINTS, WRIST_IN_HAND};

/// Finger base joint (thumb CMC, finger MCP) in the hand frame, mm: (forward, thumb side, dorsal).
const BASE: [Vec3; 5] =
    [[24.0, 22.0, -14.0], [88.0, 24.0, 0.0], [91.0, 4.0, 0.0], [85.0, -14.0, 0.0], [77.0, -30.0, 0.0]];
/// Segment lengths base→tip per finger, mm (adult hand, after published anthropometry tables).
const SEGMENTS: [[f64; 3]; 5] =
    [[40.0, 32.0, 28.0], [42.0, 25.0, 21.0], [46.0, 28.0, 23.0], [43.0, 27.0, 23.0], [33.0, 20.0, 19.0]];
/// Spread of each finger towards the thumb side at rest, degrees (thumb handled separately).
const SPREAD: [f64; 5] = [0.0, 7.0, 0.0, -7.0, -15.0];
/// Maximal flexion of the three joints of each finger, degrees.
const MAX_FLEX: [[f64; 3]; 5] =
    [[25.0, 45.0, 55.0], [70.0, 95.0, 65.0], [72.0, 100.0, 65.0], [72.0, 100.0, 65.0], [75.0, 95.0, 60.0]];

/// The per-episode hand shape: an overall scale of the skeleton.
#[derive(Debug, Clone, Copy)]
pub struct HandShape {
    /// Scale of every bone, ~0.9–1.1.
    pub scale: f64,
}

/// The articulation of a hand at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HandPose {
    /// Wrist position, world mm.
    pub wrist: Vec3,
    /// Heading of the fingers in the table plane, radians (0 = +x).
    pub yaw: f64,
    /// Fingers tilted downwards, radians.
    pub pitch: f64,
    /// Rotation about the forward axis, radians (0 = palm down; positive turns the palm towards
    /// the thumb side).
    pub roll: f64,
    /// Finger flexion, 0 open … 1 fist.
    pub flex: f64,
}

/// The hand frame: forward (wrist → middle finger), thumb side, dorsal (back of the hand).
pub fn frame(hand: Hand, p: &HandPose) -> [Vec3; 3] {
    let (sy, cy) = p.yaw.sin_cos();
    let (sp, cp) = p.pitch.sin_cos();
    let f = [cp * cy, cp * sy, -sp];
    let up0 = normalize(sub([0.0, 0.0, 1.0], scale(f, f[2])));
    let side0 = match hand {
        Hand::Right => cross(up0, f),
        Hand::Left => cross(f, up0),
    };
    // Positive roll turns the dorsal axis away from the thumb side (palm towards the thumb side).
    let (sr, cr) = p.roll.sin_cos();
    let up = normalize(sub(scale(up0, cr), scale(side0, sr)));
    let side = normalize(add(scale(side0, cr), scale(up0, sr)));
    [f, side, up]
}

/// A point given in the hand frame, in world coordinates.
pub fn to_world(hand: Hand, p: &HandPose, local: Vec3) -> Vec3 {
    let [f, s, u] = frame(hand, p);
    add(p.wrist, add(add(scale(f, local[0]), scale(s, local[1])), scale(u, local[2])))
}

/// The point between thumb and fingers where objects are held, in the hand frame.
pub const GRIP: Vec3 = [78.0, 8.0, -32.0];

/// The 21 joints of one hand in world coordinates, InterHand order (tip→base per finger, wrist
/// last). `flex_jitter` scales each finger's flexion (per-episode variation).
pub fn joints(
    hand: Hand,
    shape: &HandShape,
    p: &HandPose,
    flex_jitter: &[f64; 5],
) -> [Vec3; NUM_HAND_JOINTS] {
    let [f, s, u] = frame(hand, p);
    let local = |v: Vec3| add(add(scale(f, v[0]), scale(s, v[1])), scale(u, v[2]));
    let mut out = [[0.0; 3]; NUM_HAND_JOINTS];
    out[WRIST_IN_HAND] = p.wrist;
    for finger in 0..5 {
        let base = add(p.wrist, scale(local(BASE[finger]), shape.scale));
        // Rest direction and the direction the finger curls towards.
        let (dir, curl) = if finger == 0 {
            (normalize(local([0.62, 0.7, -0.35])), normalize(local([0.3, -0.75, -0.6])))
        } else {
            let a = SPREAD[finger].to_radians();
            (local([a.cos(), a.sin(), 0.0]), local([0.0, 0.0, -1.0]))
        };
        let flex = (p.flex * flex_jitter[finger]).clamp(0.0, 1.0);
        let mut pos = base;
        let mut angle = 0.0;
        out[finger * 4 + 3] = base;
        for seg in 0..3 {
            angle += (MAX_FLEX[finger][seg] * flex).to_radians();
            // Slight natural curl even when open.
            let a = angle + 0.08 * (seg as f64 + 1.0);
            let d = normalize(add(scale(dir, a.cos()), scale(curl, a.sin())));
            pos = add(pos, scale(d, SEGMENTS[finger][seg] * shape.scale));
            out[finger * 4 + 2 - seg] = pos;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use hands::camera::norm;
    use hands::joints::hand_parent;

    fn pose(flex: f64) -> HandPose {
        HandPose { wrist: [0.0, 0.0, 100.0], yaw: 0.5, pitch: 0.3, roll: 0.2, flex }
    }

    #[test]
    fn bone_lengths_are_anatomical_and_fixed_under_flexion() {
        let shape = HandShape { scale: 1.0 };
        let open = joints(Hand::Right, &shape, &pose(0.0), &[1.0; 5]);
        let fist = joints(Hand::Right, &shape, &pose(1.0), &[1.0; 5]);
        for j in 0..NUM_HAND_JOINTS {
            if let Some(p) = hand_parent(j) {
                let a = norm(sub(open[j], open[p]));
                let b = norm(sub(fist[j], fist[p]));
                assert!((a - b).abs() < 1e-9, "bone {j}-{p}");
                assert!((15.0..100.0).contains(&a), "bone {j}-{p} is {a} mm");
            }
        }
        // Flexion brings the index tip towards the wrist.
        assert!(norm(sub(fist[4], fist[20])) < norm(sub(open[4], open[20])) - 30.0);
    }

    #[test]
    fn left_hand_mirrors_the_thumb_side() {
        let shape = HandShape { scale: 1.0 };
        let p =
            HandPose { wrist: [0.0; 3], yaw: std::f64::consts::FRAC_PI_2, pitch: 0.0, roll: 0.0, flex: 0.0 };
        // Fingers point +y, palm down: the right thumb is at -x, the left at +x.
        let r = joints(Hand::Right, &shape, &p, &[1.0; 5]);
        let l = joints(Hand::Left, &shape, &p, &[1.0; 5]);
        assert!(r[0][0] < -20.0 && l[0][0] > 20.0);
        assert!(r[8][1] > 150.0); // middle tip far forward
    }
}
