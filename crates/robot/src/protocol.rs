//! The local protocol between a simulator harness (Python: CALVIN's simulator, Meta-World) and a
//! policy served by this project (docs/robot.md, "The harness protocol").
//!
//! The harness starts the policy as a child process and talks to it over the child's stdin and
//! stdout. Every message is one frame:
//!
//! ```text
//! u32 LE  N      bytes that follow
//! u32 LE  H      bytes of the JSON header
//! H bytes        the header: a JSON object with a "type"
//! N − 4 − H      the payload: raw bytes the header points into (camera images)
//! ```
//!
//! Harness → policy: `hello` (protocol version, suite, action and state sizes, camera sizes),
//! `reset` (a new subtask: its instruction and task name; the policy clears its history),
//! `step` (one observation: `robot_obs` and the images, each `{name, height, width, offset}` into
//! the payload as `[height, width, 3]` uint8), `close`. Policy → harness: `ready` after `hello`,
//! `ack` after `reset`, `action` after each `step` (`action_dim` finite numbers), `error` when a
//! message cannot be served (then the policy stops). Python's side is
//! `scripts/robot/protocol.py`; each side is tested against a fake of the other.

use serde::{Deserialize, Serialize};
use std::io::{Read, Write};

/// The protocol version both sides must speak.
pub const PROTOCOL: u32 = 1;
/// The largest frame accepted (a 200 px and an 84 px camera are about 140 kB).
pub const MAX_FRAME: usize = 64 << 20;

/// A protocol failure: what was wrong, in words for the harness's log.
#[derive(Debug, Clone, PartialEq)]
pub struct ProtocolError(pub String);

impl std::fmt::Display for ProtocolError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "harness protocol: {}", self.0)
    }
}

impl std::error::Error for ProtocolError {}

fn err<T>(m: impl Into<String>) -> Result<T, ProtocolError> {
    Err(ProtocolError(m.into()))
}

/// Where an image lies in a `step` frame's payload.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImageRef {
    /// Camera name (`rgb_static`, `rgb_gripper`).
    pub name: String,
    /// Rows.
    pub height: usize,
    /// Columns.
    pub width: usize,
    /// Byte offset into the payload; the image is `height · width · 3` bytes.
    pub offset: usize,
}

/// A message's header.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Header {
    /// Harness → policy, first: what the harness will send and expect.
    Hello {
        /// Must be [`PROTOCOL`].
        protocol: u32,
        /// `calvin` or `metaworld`.
        suite: String,
        /// Numbers per action.
        action_dim: usize,
        /// Numbers of `robot_obs`.
        robot_obs_dim: usize,
        /// Camera name → `[height, width]`.
        cameras: std::collections::BTreeMap<String, [usize; 2]>,
    },
    /// Policy → harness, after `hello`.
    Ready {
        /// [`PROTOCOL`].
        protocol: u32,
        /// The policy's name (the run it serves).
        name: String,
    },
    /// Harness → policy: a new subtask starts.
    Reset {
        /// The instruction.
        instruction: String,
        /// The task name.
        task: String,
    },
    /// Policy → harness, after `reset`.
    Ack,
    /// Harness → policy: one observation.
    Step {
        /// Step within the subtask, from 0.
        t: usize,
        /// The robot state.
        robot_obs: Vec<f32>,
        /// The images in the payload.
        images: Vec<ImageRef>,
    },
    /// Policy → harness: the action for the last `step`.
    Action {
        /// `action_dim` numbers.
        action: Vec<f32>,
    },
    /// Harness → policy: the end.
    Close,
    /// Either side: the message could not be served.
    Error {
        /// Why.
        message: String,
    },
}

/// Writes one frame.
pub fn write_frame(w: &mut dyn Write, header: &Header, payload: &[u8]) -> std::io::Result<()> {
    let h = serde_json::to_vec(header).map_err(std::io::Error::other)?;
    let n = 4 + h.len() + payload.len();
    w.write_all(&(n as u32).to_le_bytes())?;
    w.write_all(&(h.len() as u32).to_le_bytes())?;
    w.write_all(&h)?;
    w.write_all(payload)?;
    w.flush()
}

/// Reads one frame; `Ok(None)` at a clean end of the stream (before a frame starts).
pub fn read_frame(r: &mut dyn Read) -> Result<Option<(Header, Vec<u8>)>, ProtocolError> {
    let mut len = [0u8; 4];
    match r.read(&mut len[..1]) {
        Ok(0) => return Ok(None),
        Ok(_) => {}
        Err(e) => return err(format!("reading a frame length: {e}")),
    }
    r.read_exact(&mut len[1..]).map_err(|e| ProtocolError(format!("truncated frame length: {e}")))?;
    let n = u32::from_le_bytes(len) as usize;
    if !(4..=MAX_FRAME).contains(&n) {
        return err(format!("frame length {n} outside 4..={MAX_FRAME}"));
    }
    let mut body = vec![0u8; n];
    r.read_exact(&mut body).map_err(|e| ProtocolError(format!("truncated frame of {n} bytes: {e}")))?;
    let h = u32::from_le_bytes([body[0], body[1], body[2], body[3]]) as usize;
    if 4 + h > n {
        return err(format!("header length {h} exceeds the frame's {n} bytes"));
    }
    let header: Header = serde_json::from_slice(&body[4..4 + h])
        .map_err(|e| ProtocolError(format!("header is not a message: {e}")))?;
    Ok(Some((header, body[4 + h..].to_vec())))
}

/// One observation as the policy receives it.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// Step within the subtask.
    pub t: usize,
    /// The robot state.
    pub robot_obs: Vec<f32>,
    /// Camera name → (height, width, `[height, width, 3]` bytes).
    pub images: std::collections::BTreeMap<String, (usize, usize, Vec<u8>)>,
}

/// What a served policy does.
pub trait Policy {
    /// Its name, sent in `ready`.
    fn name(&self) -> String;
    /// A new subtask: clear the history.
    fn reset(&mut self, instruction: &str, task: &str) -> Result<(), String>;
    /// The action for an observation (`action_dim` numbers).
    fn act(&mut self, obs: &Observation) -> Result<Vec<f32>, String>;
}

/// What a served session did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Served {
    /// `reset` messages.
    pub resets: usize,
    /// `step` messages answered.
    pub steps: usize,
}

/// Serves `policy` to a harness until `close` or the end of the stream. Every failure is sent
/// to the harness as an `error` message before it is returned.
pub fn serve(r: &mut dyn Read, w: &mut dyn Write, policy: &mut dyn Policy) -> Result<Served, ProtocolError> {
    let fail = |w: &mut dyn Write, e: ProtocolError| -> Result<Served, ProtocolError> {
        let _ = write_frame(w, &Header::Error { message: e.0.clone() }, &[]);
        Err(e)
    };
    let io = |e: std::io::Error| ProtocolError(format!("writing a reply: {e}"));
    let (action_dim, robot_obs_dim, cameras) = match read_frame(r) {
        Ok(Some((Header::Hello { protocol, action_dim, robot_obs_dim, cameras, .. }, _))) => {
            if protocol != PROTOCOL {
                return fail(w, ProtocolError(format!("protocol {protocol}, this policy speaks {PROTOCOL}")));
            }
            (action_dim, robot_obs_dim, cameras)
        }
        Ok(Some((h, _))) => return fail(w, ProtocolError(format!("expected `hello` first, got {h:?}"))),
        Ok(None) => return err("the stream ended before `hello`"),
        Err(e) => return fail(w, e),
    };
    write_frame(w, &Header::Ready { protocol: PROTOCOL, name: policy.name() }, &[]).map_err(io)?;
    let mut done = Served::default();
    loop {
        let (header, payload) = match read_frame(r) {
            Ok(Some(m)) => m,
            Ok(None) => return Ok(done),
            Err(e) => return fail(w, e),
        };
        match header {
            Header::Reset { instruction, task } => {
                if let Err(m) = policy.reset(&instruction, &task) {
                    return fail(w, ProtocolError(format!("reset for `{task}`: {m}")));
                }
                done.resets += 1;
                write_frame(w, &Header::Ack, &[]).map_err(io)?;
            }
            Header::Step { t, robot_obs, images } => {
                if robot_obs.len() != robot_obs_dim {
                    return fail(
                        w,
                        ProtocolError(format!(
                            "step {t}: robot_obs has {}, hello said {robot_obs_dim}",
                            robot_obs.len()
                        )),
                    );
                }
                let mut obs = Observation { t, robot_obs, images: Default::default() };
                for im in images {
                    let Some(&[h, wd]) = cameras.get(&im.name).map(|s| s.as_slice()) else {
                        return fail(
                            w,
                            ProtocolError(format!("step {t}: camera `{}` was not in hello", im.name)),
                        );
                    };
                    let n = h * wd * 3;
                    if (im.height, im.width) != (h, wd) || im.offset + n > payload.len() {
                        return fail(
                            w,
                            ProtocolError(format!(
                                "step {t}: image `{}` is {}×{} at offset {} of a {}-byte payload; hello said {h}×{wd}",
                                im.name,
                                im.height,
                                im.width,
                                im.offset,
                                payload.len()
                            )),
                        );
                    }
                    obs.images.insert(im.name, (h, wd, payload[im.offset..im.offset + n].to_vec()));
                }
                let action = match policy.act(&obs) {
                    Ok(a) => a,
                    Err(m) => return fail(w, ProtocolError(format!("step {t}: {m}"))),
                };
                if action.len() != action_dim || action.iter().any(|x| !x.is_finite()) {
                    return fail(
                        w,
                        ProtocolError(format!(
                            "step {t}: the policy gave {action:?}, need {action_dim} finite numbers"
                        )),
                    );
                }
                done.steps += 1;
                write_frame(w, &Header::Action { action }, &[]).map_err(io)?;
            }
            Header::Close => return Ok(done),
            h => return fail(w, ProtocolError(format!("unexpected message {h:?}"))),
        }
    }
}

/// The policy that does nothing: a zero motion with the gripper kept open. CALVIN's protocol
/// must score it at 0 completed tasks.
#[derive(Debug, Clone)]
pub struct Idle {
    /// Numbers per action.
    pub action_dim: usize,
}

impl Policy for Idle {
    fn name(&self) -> String {
        "idle".into()
    }
    fn reset(&mut self, _: &str, _: &str) -> Result<(), String> {
        Ok(())
    }
    fn act(&mut self, _: &Observation) -> Result<Vec<f32>, String> {
        let mut a = vec![0.0; self.action_dim];
        if let Some(g) = a.last_mut() {
            *g = 1.0;
        }
        Ok(a)
    }
}
