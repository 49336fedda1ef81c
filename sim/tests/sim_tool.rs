//! The `sim-tool` commands as a user runs them: `reach` (the table of which targets can be held,
//! and clear refusals of bad arguments) and `bench-step` (its output, on one thread and several).

use std::process::Command;

fn sim_tool(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_sim-tool"))
        .args(args)
        .output()
        .expect("sim-tool runs")
}

/// The data rows of the Markdown table: (degrees, residual N m, holdable).
fn rows(stdout: &str) -> Vec<(f64, f64, bool)> {
    stdout
        .lines()
        .filter(|l| l.starts_with("| -") || l.starts_with("| 0") || l.starts_with("| 1"))
        .filter(|l| !l.starts_with("|---"))
        .map(|l| {
            let cells: Vec<&str> = l.trim_matches('|').split('|').map(str::trim).collect();
            (
                cells[0].parse().expect("degrees"),
                cells[1].parse().expect("residual"),
                cells[5] == "yes",
            )
        })
        .collect()
}

#[test]
fn reach_prints_which_flexion_targets_can_be_held() {
    let out = sim_tool(&[
        "reach",
        "--force-scale",
        "2.1459",
        "--from",
        "-20",
        "--to",
        "10",
        "--step",
        "10",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).expect("utf-8");
    assert!(text.contains("| flexion deg | residual N m |"), "{text}");
    let rows = rows(&text);
    let degrees: Vec<f64> = rows.iter().map(|r| r.0).collect();
    assert_eq!(degrees, vec![-20.0, -10.0, 0.0, 10.0], "{text}");
    // -20 degrees of flexion (extension) is beyond what the muscles hold; the rest is not.
    assert!(!rows[0].2 && rows[0].1 > 1.0, "{text}");
    assert!(rows[1..].iter().all(|r| r.2 && r.1 < 1e-3), "{text}");
}

#[test]
fn reach_refuses_bad_arguments() {
    for args in [
        &["reach", "--step", "0"][..],
        &["reach", "--from", "10", "--to", "-10"],
        &["reach", "--axis", "twist"],
        &["reach", "--force-scale", "-1"],
        &["reach", "--force-scale"],
    ] {
        let out = sim_tool(args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        assert!(
            String::from_utf8_lossy(&out.stderr).contains("usage"),
            "{args:?}"
        );
    }
    let out = sim_tool(&["reach", "--model", "point2point"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("L1..L5"));
}

#[test]
fn bench_step_reports_its_steps_on_one_thread_and_several() {
    for (threads, expected) in [(None, 1), (Some("1"), 1), (Some("3"), 3)] {
        let mut args = vec!["bench-step", "--steps", "5"];
        if let Some(t) = threads {
            args.extend(["--threads", t]);
        }
        let out = sim_tool(&args);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
        assert_eq!(v["steps"], 5, "{v}");
        assert_eq!(v["threads"], expected, "{v}");
        let us = v["us_per_step"].as_f64().expect("us_per_step");
        assert!(us.is_finite() && us > 0.0, "{v}");
    }
    for bad in ["0", "-1", "two", ""] {
        let out = sim_tool(&["bench-step", "--steps", "5", "--threads", bad]);
        assert_eq!(out.status.code(), Some(2), "--threads {bad:?}");
        assert!(
            String::from_utf8_lossy(&out.stderr).contains("--threads T"),
            "--threads {bad:?}"
        );
    }
}
