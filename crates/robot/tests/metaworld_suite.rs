//! The Meta-World suite (`scripts/robot/metaworld_suite.py collect`) writes what the CALVIN
//! reader reads. Needs a Python with the suite's requirements (`scripts/robot/requirements.txt`):
//! `EXO2EGOPOSE_ROBOT_PYTHON=/path/to/python`, else `python3` if it imports metaworld; skipped
//! with a message otherwise.

use robot::calvin::{Split, WindowConfig};
use std::path::Path;
use std::process::Command;

fn suite_python() -> Option<String> {
    let py = std::env::var("EXO2EGOPOSE_ROBOT_PYTHON").unwrap_or_else(|_| "python3".into());
    let ok = Command::new(&py).args(["-c", "import metaworld, mujoco, yaml"]).output().ok()?.status.success();
    ok.then_some(py)
}

#[test]
fn the_collected_demonstrations_read_back_as_a_calvin_dataset() {
    let Some(py) = suite_python() else {
        eprintln!(
            "skipped: no Python with metaworld, mujoco and pyyaml (set EXO2EGOPOSE_ROBOT_PYTHON to one \
             made from scripts/robot/requirements.txt)"
        );
        return;
    };
    let out = std::env::temp_dir().join(format!("exo2egopose-mw-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scripts/robot/metaworld_suite.py");
    let run = || {
        let mut cmd = Command::new(&py);
        cmd.arg(&script).args(["collect", "--out"]).arg(&out);
        cmd.args([
            "--demos",
            "2",
            "--val-demos",
            "1",
            "--size",
            "32",
            "--tasks",
            "drawer-open,button-press-topdown",
        ]);
        if std::env::var_os("MUJOCO_GL").is_none() {
            cmd.env("MUJOCO_GL", "egl");
        }
        let o = cmd.output().expect("runs the suite");
        assert!(o.status.success(), "collect failed: {}", String::from_utf8_lossy(&o.stderr));
        let text = String::from_utf8_lossy(&o.stdout).into_owned();
        let last = text.lines().last().expect("a summary").to_string();
        serde_json::from_str::<serde_json::Value>(&last).expect("summary json")
    };
    let first = run();
    assert_eq!(first["kept"], 6, "{first}");
    let again = run();
    assert_eq!((again["kept"].as_u64(), again["skipped"].as_u64()), (Some(0), Some(6)), "resumed: {again}");
    let cfg = WindowConfig { min_window: 10, max_window: 10, skip_frames: 1 };
    for (split, demos) in [("training", 4), ("validation", 2)] {
        let s = Split::open(&out.join(split)).expect("opens");
        assert_eq!((s.recordings.len(), s.lang.len()), (demos, demos), "{split}");
        let tasks: std::collections::BTreeSet<&str> = s.lang.iter().map(|a| a.task.as_str()).collect();
        assert_eq!(tasks, ["open_drawer", "press_button"].into(), "{split}");
        for (a, r) in s.lang.iter().zip(&s.recordings) {
            assert_eq!((a.start, a.end), *r, "{split}: one annotation over each demo");
        }
        let lookup = s.lang_lookup(&cfg).expect("lookup");
        let w = s.load_window(&lookup, 0, 10, &cfg).expect("window");
        let f = &w.frames[0];
        assert_eq!((f.rgb_static.height, f.rgb_static.width, f.rgb_gripper.height), (32, 32, 32));
        assert!(
            f.rgb_static.data.iter().any(|&b| b != f.rgb_static.data[0]),
            "the static camera shows a scene"
        );
        assert_eq!((f.robot_obs.len(), f.scene_obs.len()), (15, 24));
        assert!(
            w.rel_actions.iter().all(|a| a.iter().all(|x| (-1.0..=1.0).contains(x))),
            "relative actions in [-1, 1]"
        );
    }
    std::fs::remove_dir_all(&out).ok();
}
