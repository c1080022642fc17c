//! The 42-joint two-hand protocol (docs/design.md §2).
//!
//! Right hand 0–20, left hand 21–41; each hand in the InterHand2.6M / AssemblyHands order: per
//! finger tip→base (thumb 0–3, index 4–7, middle 8–11, ring 12–15, pinky 16–19), wrist 20 last.
//! The Ego-Exo4D processed files use the wrist-first (OpenPose / MediaPipe) order; the
//! permutations below map between the two (docs/design.md §2; the Ego-Exo4D `annotation/ego_pose/hand` JSON keys).

/// Joints per hand.
pub const NUM_HAND_JOINTS: usize = 21;
/// Joints of both hands.
pub const NUM_JOINTS: usize = 42;
/// Index of the wrist within one hand (InterHand order).
pub const WRIST_IN_HAND: usize = 20;

/// One two-hand pose: 42 joints × xyz, in millimetres in the ego camera of its frame.
pub type Pose = [[f32; 3]; NUM_JOINTS];
/// Per-joint validity of a [`Pose`].
pub type Validity = [bool; NUM_JOINTS];

/// One of the two hands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Hand {
    /// Joints 0–20.
    Right,
    /// Joints 21–41.
    Left,
}

impl Hand {
    /// Both hands, in joint order.
    pub const BOTH: [Hand; 2] = [Hand::Right, Hand::Left];

    /// First joint index of this hand.
    pub fn base(self) -> usize {
        match self {
            Hand::Right => 0,
            Hand::Left => NUM_HAND_JOINTS,
        }
    }

    /// The wrist (root) joint: 20 for the right hand, 41 for the left.
    pub fn wrist(self) -> usize {
        self.base() + WRIST_IN_HAND
    }

    /// The joint indices of this hand.
    pub fn joints(self) -> std::ops::Range<usize> {
        self.base()..self.base() + NUM_HAND_JOINTS
    }

    /// The hand a joint index belongs to.
    ///
    /// # Panics
    /// If `joint >= 42` (an internal invariant: joint indices come from this module).
    pub fn of_joint(joint: usize) -> Hand {
        assert!(joint < NUM_JOINTS, "joint index {joint} out of range 0..42");
        if joint < NUM_HAND_JOINTS { Hand::Right } else { Hand::Left }
    }

    /// `"right"` or `"left"`.
    pub fn name(self) -> &'static str {
        match self {
            Hand::Right => "right",
            Hand::Left => "left",
        }
    }
}

/// Finger names in protocol order.
pub const FINGERS: [&str; 5] = ["thumb", "index", "middle", "ring", "pinky"];

/// Name of a joint within one hand, InterHand order: `thumb4` (tip) … `thumb1`, …, `wrist`.
pub fn hand_joint_name(j: usize) -> String {
    if j == WRIST_IN_HAND { "wrist".to_string() } else { format!("{}{}", FINGERS[j / 4], 4 - j % 4) }
}

/// Full name of a joint, with the side prefix used by InterHand2.6M's `skeleton.txt`:
/// `r_thumb4` … `r_wrist` (0–20), `l_thumb4` … `l_wrist` (21–41).
pub fn joint_name(joint: usize) -> String {
    let hand = Hand::of_joint(joint);
    let prefix = if hand == Hand::Right { "r" } else { "l" };
    format!("{prefix}_{}", hand_joint_name(joint - hand.base()))
}

/// Parent of a joint within one hand (InterHand order); `None` for the wrist.
pub fn hand_parent(j: usize) -> Option<usize> {
    match j {
        WRIST_IN_HAND => None,
        j if j % 4 == 3 => Some(WRIST_IN_HAND),
        j => Some(j + 1),
    }
}

/// Parent of a joint in the 42-joint protocol; `None` for the two wrists.
pub fn parent(joint: usize) -> Option<usize> {
    let base = Hand::of_joint(joint).base();
    hand_parent(joint - base).map(|p| p + base)
}

/// The 40 bones (child, parent) of both hands, for drawing and bone-length checks.
pub fn bones() -> Vec<(usize, usize)> {
    (0..NUM_JOINTS).filter_map(|j| parent(j).map(|p| (j, p))).collect()
}

/// `egoexo[k] = interhand[EE_FROM_IH[k]]` for one hand (docs/design.md §2).
pub const EE_FROM_IH: [usize; NUM_HAND_JOINTS] =
    [20, 3, 2, 1, 0, 7, 6, 5, 4, 11, 10, 9, 8, 15, 14, 13, 12, 19, 18, 17, 16];
/// `interhand[i] = egoexo[IH_FROM_EE[i]]` for one hand (docs/design.md §2).
pub const IH_FROM_EE: [usize; NUM_HAND_JOINTS] =
    [4, 3, 2, 1, 8, 7, 6, 5, 12, 11, 10, 9, 16, 15, 14, 13, 20, 19, 18, 17, 0];

fn permute42<T: Copy>(src: &[T; NUM_JOINTS], table: &[usize; NUM_HAND_JOINTS]) -> [T; NUM_JOINTS] {
    std::array::from_fn(|k| {
        let base = if k < NUM_HAND_JOINTS { 0 } else { NUM_HAND_JOINTS };
        src[base + table[k - base]]
    })
}

/// Reorders 42 per-joint values from the Ego-Exo4D (wrist-first) order into the protocol order.
pub fn from_egoexo_order<T: Copy>(egoexo: &[T; NUM_JOINTS]) -> [T; NUM_JOINTS] {
    permute42(egoexo, &IH_FROM_EE)
}

/// Reorders 42 per-joint values from the protocol order into the Ego-Exo4D (wrist-first) order.
pub fn to_egoexo_order<T: Copy>(interhand: &[T; NUM_JOINTS]) -> [T; NUM_JOINTS] {
    permute42(interhand, &EE_FROM_IH)
}

/// Index in the protocol order of a raw Ego-Exo4D joint key such as `right_index_2` or
/// `left_wrist` (docs/design.md §2); `None` for an unknown key.
pub fn index_of_egoexo_key(key: &str) -> Option<usize> {
    let (side, rest) = key.split_once('_')?;
    let base = match side {
        "right" => 0,
        "left" => NUM_HAND_JOINTS,
        _ => return None,
    };
    if rest == "wrist" {
        return Some(base + WRIST_IN_HAND);
    }
    let (finger, k) = rest.split_once('_')?;
    let f = FINGERS.iter().position(|n| *n == finger)?;
    let k: usize = k.parse().ok()?;
    if !(1..=4).contains(&k) {
        return None;
    }
    Some(base + f * 4 + (4 - k))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_and_parents_follow_interhand_skeleton() {
        assert_eq!(joint_name(0), "r_thumb4");
        assert_eq!(joint_name(3), "r_thumb1");
        assert_eq!(joint_name(20), "r_wrist");
        assert_eq!(joint_name(25), "l_index4");
        assert_eq!(joint_name(41), "l_wrist");
        assert_eq!(parent(0), Some(1));
        assert_eq!(parent(3), Some(20));
        assert_eq!(parent(19), Some(20));
        assert_eq!(parent(20), None);
        assert_eq!(parent(21), Some(22));
        assert_eq!(parent(24), Some(41));
        assert_eq!(parent(41), None);
        assert_eq!(bones().len(), 40);
        assert_eq!(Hand::Right.wrist(), 20);
        assert_eq!(Hand::Left.wrist(), 41);
        assert_eq!(Hand::of_joint(21), Hand::Left);
    }

    #[test]
    fn permutations_are_inverse_and_match_names() {
        let ids: [usize; NUM_JOINTS] = std::array::from_fn(|i| i);
        assert_eq!(from_egoexo_order(&to_egoexo_order(&ids)), ids);
        assert_eq!(to_egoexo_order(&from_egoexo_order(&ids)), ids);
        // Ego-Exo4D index 0 is the right wrist, 4 the thumb tip, 21 the left wrist.
        let ee = to_egoexo_order(&ids);
        assert_eq!(ee[0], 20);
        assert_eq!(ee[4], 0);
        assert_eq!(ee[1], 3);
        assert_eq!(ee[21], 41);
        assert_eq!(ee[41], 37);
    }

    #[test]
    fn egoexo_keys_map_to_protocol_indices() {
        assert_eq!(index_of_egoexo_key("right_wrist"), Some(20));
        assert_eq!(index_of_egoexo_key("right_thumb_4"), Some(0));
        assert_eq!(index_of_egoexo_key("right_thumb_1"), Some(3));
        assert_eq!(index_of_egoexo_key("left_pinky_1"), Some(40));
        assert_eq!(index_of_egoexo_key("left_index_2"), Some(21 + 4 + 2));
        assert_eq!(index_of_egoexo_key("left_index_5"), None);
        assert_eq!(index_of_egoexo_key("middle_index_1"), None);
        for j in 0..NUM_JOINTS {
            let name = joint_name(j);
            assert!(name.starts_with("r_") || name.starts_with("l_"));
        }
    }
}
