//! The policy side of the harness protocol against a fake harness: one written here frame by
//! frame, and Python's own (`scripts/robot/protocol.py --fake-harness`) where Python is present.

use robot::protocol::{Header, Idle, ImageRef, Observation, Policy, read_frame, serve, write_frame};
use std::collections::BTreeMap;
use std::io::Cursor;

/// A policy that records what it was given and answers with robot_obs and image means.
#[derive(Default)]
struct Echo {
    resets: Vec<(String, String)>,
    seen: Vec<Observation>,
}

impl Policy for Echo {
    fn name(&self) -> String {
        "echo".into()
    }
    fn reset(&mut self, instruction: &str, task: &str) -> Result<(), String> {
        self.resets.push((instruction.into(), task.into()));
        Ok(())
    }
    fn act(&mut self, obs: &Observation) -> Result<Vec<f32>, String> {
        self.seen.push(obs.clone());
        let mean = |b: &[u8]| b.iter().map(|&x| x as f32).sum::<f32>() / b.len() as f32;
        let mut a = obs.robot_obs.clone();
        a.extend(obs.images.values().map(|(_, _, b)| mean(b)));
        Ok(a)
    }
}

fn hello(action_dim: usize) -> Header {
    let cameras: BTreeMap<String, [usize; 2]> = [("rgb_static".to_string(), [2, 3])].into();
    Header::Hello { protocol: 1, suite: "calvin".into(), action_dim, robot_obs_dim: 2, cameras }
}

fn step(t: usize, robot_obs: Vec<f32>, fill: u8) -> (Header, Vec<u8>) {
    let images = vec![ImageRef { name: "rgb_static".into(), height: 2, width: 3, offset: 0 }];
    (Header::Step { t, robot_obs, images }, vec![fill; 18])
}

fn replies(bytes: Vec<u8>) -> Vec<Header> {
    let mut r = Cursor::new(bytes);
    let mut out = Vec::new();
    while let Some((h, _)) = read_frame(&mut r).expect("frame") {
        out.push(h);
    }
    out
}

#[test]
fn a_session_is_served_in_order() {
    let mut input = Vec::new();
    write_frame(&mut input, &hello(3), &[]).expect("write");
    write_frame(
        &mut input,
        &Header::Reset { instruction: "open the drawer".into(), task: "open_drawer".into() },
        &[],
    )
    .expect("write");
    for t in 0..2 {
        let (h, p) = step(t, vec![t as f32, 0.5], 10 * t as u8 + 1);
        write_frame(&mut input, &h, &p).expect("write");
    }
    write_frame(&mut input, &Header::Close, &[]).expect("write");
    let (mut out, mut policy) = (Vec::new(), Echo::default());
    let done = serve(&mut Cursor::new(input), &mut out, &mut policy).expect("served");
    assert_eq!((done.resets, done.steps), (1, 2));
    assert_eq!(policy.resets, [("open the drawer".to_string(), "open_drawer".to_string())]);
    assert_eq!(policy.seen[1].images["rgb_static"], (2, 3, vec![11; 18]));
    assert_eq!(
        replies(out),
        [
            Header::Ready { protocol: 1, name: "echo".into() },
            Header::Ack,
            Header::Action { action: vec![0.0, 0.5, 1.0] },
            Header::Action { action: vec![1.0, 0.5, 11.0] },
        ]
    );
}

/// Serves `frames` to the echo policy; the error and the last reply, which must be `error`.
fn refused(frames: &[(Header, Vec<u8>)], action_dim: usize) -> (String, Header) {
    let mut input = Vec::new();
    write_frame(&mut input, &hello(action_dim), &[]).expect("write");
    for (h, p) in frames {
        write_frame(&mut input, h, p).expect("write");
    }
    let mut out = Vec::new();
    let e = serve(&mut Cursor::new(input), &mut out, &mut Echo::default()).expect_err("refused");
    let last = replies(out).pop().expect("a reply");
    assert!(matches!(&last, Header::Error { message } if *message == e.0), "{last:?} vs {e}");
    (e.0, last)
}

#[test]
fn malformed_sessions_are_refused_with_an_error_message() {
    let (e, _) = refused(&[step(0, vec![1.0], 0)], 3);
    assert!(e.contains("robot_obs has 1, hello said 2"), "{e}");
    let (mut h, p) = step(0, vec![1.0, 2.0], 0);
    if let Header::Step { images, .. } = &mut h {
        images[0].name = "rgb_gripper".into();
    }
    let (e, _) = refused(&[(h, p)], 3);
    assert!(e.contains("camera `rgb_gripper` was not in hello"), "{e}");
    let (h, _) = step(0, vec![1.0, 2.0], 0);
    let (e, _) = refused(&[(h, vec![0; 5])], 3);
    assert!(e.contains("5-byte payload"), "{e}");
    // The echo policy's action has 3 numbers; a harness that wants 7 is told.
    let (e, _) = refused(&[step(0, vec![1.0, 2.0], 0)], 7);
    assert!(e.contains("need 7 finite numbers"), "{e}");
    let (e, _) = refused(&[(Header::Ack, vec![])], 3);
    assert!(e.contains("unexpected message"), "{e}");
    // A wrong version, and garbage instead of a frame.
    let mut input = Vec::new();
    if let Header::Hello { suite, action_dim, robot_obs_dim, cameras, .. } = hello(3) {
        write_frame(
            &mut input,
            &Header::Hello { protocol: 2, suite, action_dim, robot_obs_dim, cameras },
            &[],
        )
        .expect("write");
    }
    let e = serve(&mut Cursor::new(input), &mut Vec::new(), &mut Echo::default()).expect_err("version");
    assert!(e.0.contains("protocol 2"), "{e}");
    let e =
        serve(&mut Cursor::new(vec![255u8; 16]), &mut Vec::new(), &mut Echo::default()).expect_err("garbage");
    assert!(e.0.contains("frame length"), "{e}");
}

#[test]
fn pythons_harness_is_served_the_idle_policy() {
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scripts/robot/protocol.py");
    let child = std::process::Command::new("python3")
        .arg(&script)
        .arg("--fake-harness")
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn();
    let Ok(mut child) = child else {
        eprintln!("skipped: python3 is not on PATH (the Rust-side protocol tests above still ran)");
        return;
    };
    let mut from = child.stdout.take().expect("stdout");
    let mut to = child.stdin.take().expect("stdin");
    let done = serve(&mut from, &mut to, &mut Idle { action_dim: 7 }).expect("served");
    drop(to);
    let out = child.wait_with_output().expect("harness exits");
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "the Python harness failed: {log}");
    assert_eq!((done.resets, done.steps), (1, 3));
    let report: serde_json::Value = serde_json::from_str(log.trim()).expect("the harness's report");
    assert_eq!(report["policy"], "idle");
    let idle = serde_json::json!([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]);
    assert_eq!(report["actions"], serde_json::json!([idle, idle, idle]));
}
