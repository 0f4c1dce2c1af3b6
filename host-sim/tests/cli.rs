//! The command line as a user meets it.

use std::process::{Command, Output};

fn host_sim(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_host-sim")).args(args).output().expect("host-sim runs")
}

#[test]
fn default_run_prints_the_table() {
    let out = host_sim(&[]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("method `precise`"), "{text}");
    assert!(text.contains("reached end: yes"), "{text}");
    assert!(text.contains("paper std"), "{text}");
}

#[test]
fn json_has_the_documented_fields() {
    for method in ["paper", "precise"] {
        let out = host_sim(&["run", "--method", method, "--json"]);
        assert!(out.status.success());
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
        assert_eq!(v["method"], method);
        assert_eq!(v["ts"].as_f64().map(|t| (t - 0.1).abs() < 1e-6), Some(true));
        assert!(v["approach_steps"].as_u64().unwrap() > 0);
        assert!(v["insertion_steps"].as_u64().unwrap() > 0);
        assert_eq!(v["reached_end"], true);
        for key in ["rcm_error_mm", "path_error_mm", "path_error_true_mm"] {
            for stat in ["mean", "std", "rms", "max"] {
                assert!(v[key][stat].is_f64(), "{key}.{stat}");
            }
        }
        assert_eq!(v["twist_digest"].as_str().map(str::len), Some(16));
    }
}

#[test]
fn flags_change_the_run() {
    let out = host_sim(&["--ts", "0.01", "--v-tissue", "0.005", "--json"]);
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!((v["ts"].as_f64().unwrap() - 0.01).abs() < 1e-9);
    assert!((v["v_tissue"].as_f64().unwrap() - 0.005).abs() < 1e-9);
}

#[test]
fn bad_values_get_a_clear_error_and_no_run() {
    let out = host_sim(&["--v-tissue", "-0.001"]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("v_tissue_m_s must be > 0"), "{err}");
    assert!(out.stdout.is_empty());

    // β = −10 needs Ts < 0.2 s.
    let out = host_sim(&["--ts", "0.25"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("beta_per_s"), "{}", String::from_utf8_lossy(&out.stderr));

    let out = host_sim(&["--ts", "nan"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("period_s is NaN"));
}
