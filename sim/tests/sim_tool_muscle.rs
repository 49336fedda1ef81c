//! `sim-tool curves` and `sim-tool muscle-force`, the probes the OpenSim comparison
//! (tests/test_muscle_curves_opensim.py) reads: they print what `sim::muscle` computes, and
//! refuse bad input.

use std::io::Write;
use std::process::{Command, Stdio};

fn sim_tool(cmd: &str, stdin: &str) -> std::process::Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_sim-tool"))
        .arg(cmd)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("sim-tool runs");
    child
        .stdin
        .take()
        .expect("stdin")
        .write_all(stdin.as_bytes())
        .expect("write stdin");
    child.wait_with_output().expect("sim-tool exits")
}

#[test]
fn curves_prints_the_muscle_curves() {
    let out = sim_tool(
        "curves",
        r#"{"active": [0.5, 1.0, 1.3], "velocity": [-0.25]}"#,
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    for (k, x) in [0.5, 1.0, 1.3].into_iter().enumerate() {
        let (y, d) = sim::muscle::active_force_length_and_slope(x);
        assert_eq!(v["active"]["value"][k].as_f64(), Some(y));
        assert_eq!(v["active"]["slope"][k].as_f64(), Some(d));
    }
    assert_eq!(
        v["velocity"]["value"][0].as_f64(),
        Some(sim::muscle::force_velocity(-0.25))
    );
    assert_eq!(v["passive"]["value"].as_array().map(Vec::len), Some(0));
}

#[test]
fn muscle_force_prints_rigid_and_compliant_forces() {
    let input = r#"{"muscle": {"max_force": 100.0, "optimal_fiber_length": 0.05,
        "tendon_slack_length": 0.1, "pennation_deg": 0.0, "vmax": 10.0},
        "samples": [[0.15, 0.0, 0.5], [0.15, 0.1, 0.5]]}"#;
    let out = sim_tool("muscle-force", input);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    // At optimal length, at rest: 0.5 Fmax with a rigid tendon, less with a compliant one.
    let rigid = v["rigid"][0].as_f64().expect("rigid");
    assert!((rigid - 50.0).abs() < 1e-9, "{rigid}");
    let compliant = v["compliant"][0].as_f64().expect("compliant");
    assert!(compliant > 40.0 && compliant < 50.0, "{compliant}");
    // Lengthening raises the rigid force (force-velocity).
    assert!(v["rigid"][1].as_f64().expect("rigid") > rigid);
}

#[test]
fn muscle_force_refuses_bad_input() {
    for bad in [
        r#"{"muscle": {"max_force": -1.0, "optimal_fiber_length": 0.05,
            "tendon_slack_length": 0.1, "pennation_deg": 0.0, "vmax": 10.0}, "samples": []}"#,
        r#"{"muscle": {"max_force": 1.0, "optimal_fiber_length": 0.05,
            "tendon_slack_length": 0.1, "pennation_deg": 95.0, "vmax": 10.0}, "samples": []}"#,
        r#"{"samples": []}"#,
        "not json",
    ] {
        let out = sim_tool("muscle-force", bad);
        assert!(!out.status.success(), "accepted {bad}");
        assert!(String::from_utf8_lossy(&out.stderr).contains("bad input"));
    }
}
