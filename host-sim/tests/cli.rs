//! The command line as a user drives it: print a scenario, edit it, run it; a broken
//! file; the output directory and its figures; a small sweep.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn host_sim(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_host-sim")).args(args).output().unwrap()
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("rcm-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn json(out: &Output) -> serde_json::Value {
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn print_edit_run_round_trips() {
    let dir = temp_dir("roundtrip");
    let printed = host_sim(&["scenario", "print", "paper"]);
    assert!(printed.status.success());
    let text = String::from_utf8(printed.stdout).unwrap();
    let file = dir.join("mine.toml");
    // Unedited: the same run as the built-in.
    std::fs::write(&file, &text).unwrap();
    let from_file = json(&host_sim(&["run", "--scenario", file.to_str().unwrap(), "--json"]));
    let built_in = json(&host_sim(&["run", "--json"]));
    assert_eq!(from_file["twist_digest"], built_in["twist_digest"]);
    // Edited: twice the speed, another name.
    let edited = text.replace("name = \"paper\"", "name = \"mine\"").replacen(
        "v_tissue_m_s = 0.001 ",
        "v_tissue_m_s = 0.002 ",
        1,
    );
    assert_ne!(edited, text, "the fields to edit are in the printed file");
    std::fs::write(&file, edited).unwrap();
    let r = json(&host_sim(&["run", "--scenario", file.to_str().unwrap(), "--json"]));
    assert_eq!(r["scenario"], "mine");
    assert!((r["v_tissue"].as_f64().unwrap() - 0.002).abs() < 1e-9);
    assert_eq!(r["reached_end"], true);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn every_built_in_prints_and_runs_from_its_file() {
    let dir = temp_dir("builtins");
    let list = host_sim(&["scenario", "list"]);
    let names = String::from_utf8(list.stdout).unwrap();
    assert_eq!(names.lines().count(), host_sim::scenarios::scenario::BUILT_IN.len());
    for name in names.lines() {
        let text = host_sim(&["scenario", "print", name]).stdout;
        let file = dir.join(format!("{name}.toml"));
        std::fs::write(&file, text).unwrap();
        let a = json(&host_sim(&["run", "--scenario", file.to_str().unwrap(), "--json"]));
        let b = json(&host_sim(&["run", "--scenario", name, "--json"]));
        assert_eq!(a["twist_digest"], b["twist_digest"], "{name}");
        assert_eq!(a["reached_end"], true, "{name}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The command-smoothness metric is in the default scenario's JSON report: four finite,
/// non-negative numbers, the per-second ones the per-period ones over Ts, and in the
/// text report on one line. (Its size is not asserted: the precise method's chatter at
/// small Ts is being worked on.)
#[test]
fn the_report_has_the_twist_change() {
    let r = json(&host_sim(&["run", "--json"]));
    let c = &r["twist_change_max"];
    let field = |name: &str| {
        let v = c[name].as_f64().unwrap_or_else(|| panic!("twist_change_max.{name} in {c}"));
        assert!(v.is_finite() && v >= 0.0, "{name} = {v}");
        v
    };
    let ts = r["ts"].as_f64().unwrap();
    let (lin, ang) = (field("linear_m_s"), field("angular_rad_s"));
    assert!(lin > 0.0 && ang > 0.0, "the commanded twist changes along the helix: {c}");
    assert!((field("linear_m_s2") - lin / ts).abs() <= 1e-12 * lin / ts);
    assert!((field("angular_rad_s2") - ang / ts).abs() <= 1e-12 * ang / ts);
    assert_eq!(c.as_object().unwrap().len(), 4, "{c}");
    let text = host_sim(&["run"]);
    assert!(text.status.success());
    let text = String::from_utf8(text.stdout).unwrap();
    assert_eq!(text.lines().filter(|l| l.contains("twist change")).count(), 1, "{text}");
}

/// `scenario print --out FILE`: the polyline's CSV is named relative to the file (not
/// by the build machine's absolute path), and the file runs as the built-in, from a
/// directory other than the CSV's.
#[test]
fn printed_to_a_file_a_polyline_names_its_csv_relative_to_it() {
    let dir = temp_dir("print-out");
    let file = dir.join("a").join("b").join("mine.toml");
    std::fs::create_dir_all(file.parent().unwrap()).unwrap();
    let out = host_sim(&["scenario", "print", "polyline", "--out", file.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(out.stdout.is_empty());
    let text = std::fs::read_to_string(&file).unwrap();
    let line = text.lines().find(|l| l.starts_with("file = ")).unwrap();
    let name = line.split('"').nth(1).unwrap();
    assert!(Path::new(name).is_relative() && name.starts_with("..") && name.ends_with("polyline.csv"), "{line}");
    let a = json(&host_sim(&["run", "--scenario", file.to_str().unwrap(), "--json"]));
    let b = json(&host_sim(&["run", "--scenario", "polyline", "--json"]));
    assert_eq!(a["twist_digest"], b["twist_digest"]);
    let bad = host_sim(&["scenario", "print", "paper", "--out", dir.join("no/such/dir.toml").to_str().unwrap()]);
    assert_eq!(bad.status.code(), Some(2));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_malformed_file_names_the_field() {
    let dir = temp_dir("malformed");
    let text = String::from_utf8(host_sim(&["scenario", "print", "paper"]).stdout).unwrap();
    for (from, to, expect) in [
        ("gamma = 0.3 ", "gamma = \"high\" ", "gamma"),
        ("gamma = 0.3 ", "gama = 0.3 ", "unknown field `gama`"),
        ("beta_per_s = -10.0", "beta_per_s = 1.0", "controller.beta_per_s"),
        ("[link]", "[tracker]\nrate_hz = -60.0\n\n[link]", "tracker.rate_hz"),
    ] {
        assert!(text.contains(from), "{from}");
        let file = dir.join("bad.toml");
        std::fs::write(&file, text.replacen(from, to, 1)).unwrap();
        let out = host_sim(&["run", "--scenario", file.to_str().unwrap()]);
        assert_eq!(out.status.code(), Some(2));
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(expect), "expected `{expect}` in: {err}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

fn assert_png(path: &Path) {
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert!(info.width >= 800 && info.height >= 600, "{path:?}");
    // Not blank: the figure has more than the background colour.
    let white = buf.chunks(3).filter(|p| p == &[255, 255, 255]).count();
    assert!(white < buf.len() / 3, "{path:?} is blank");
}

/// Checks that `path` is an SVG of some substance, and returns its texts (each `<text>`
/// element's, trimmed).
fn assert_svg(path: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(path).unwrap();
    let doc = roxmltree::Document::parse(&text).unwrap();
    assert_eq!(doc.root_element().tag_name().name(), "svg");
    assert!(doc.descendants().filter(|n| n.is_element()).count() > 20, "{path:?}");
    doc.descendants()
        .filter(|n| n.has_tag_name("text"))
        .map(|n| {
            n.descendants().filter(|t| t.is_text()).filter_map(|t| t.text()).collect::<String>().trim().to_string()
        })
        .collect()
}

/// Every one of `wanted` is a whole text of the figure.
fn assert_texts(path: &Path, texts: &[String], wanted: &[&str]) {
    for w in wanted {
        assert!(texts.iter().any(|t| t == w), "`{w}` is not a text of {path:?}: {texts:?}");
    }
}

#[test]
fn out_writes_the_time_series_and_figures() {
    let dir = temp_dir("out");
    let out = host_sim(&["run", "--scenario", "noisy-tracker", "--out", dir.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let csv = std::fs::read_to_string(dir.join("timeseries.csv")).unwrap();
    let mut lines = csv.lines();
    let header = lines.next().unwrap();
    assert!(header.starts_with("t_s,phase,true_x_m") && header.contains("measured_x_m"), "{header}");
    assert!(lines.count() > 1700);
    for stem in ["tip_path_3d", "errors"] {
        assert_png(&dir.join(format!("{stem}.png")));
        assert_svg(&dir.join(format!("{stem}.svg")));
    }
    // The 3D figure names its axes, with the unit, and has a legend.
    let svg = dir.join("tip_path_3d.svg");
    let texts = assert_svg(&svg);
    assert_texts(
        &svg,
        &texts,
        &["x / mm", "y / mm", "z / mm", "desired path", "tool tip (insertion)", "incision point R"],
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["seed"], 1);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_sweep_writes_its_grid_and_marks_failures() {
    let dir = temp_dir("sweep");
    // β = −25 is outside (−2/Ts, 0) = (−20, 0): refused, and kept as `invalid`.
    let out = host_sim(&[
        "sweep",
        "--x",
        "beta=-25:-5:3",
        "--y",
        "v_tissue=0.001:0.003:2",
        "--quiet",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("6 runs (4 ok, 0 unfinished, 0 diverged, 0 fault, 2 invalid)"), "{stdout}");
    let csv = std::fs::read_to_string(dir.join("sweep.csv")).unwrap();
    assert_eq!(csv.lines().count(), 7);
    assert_eq!(csv.lines().filter(|l| l.contains(",invalid,")).count(), 2);
    assert_png(&dir.join("heatmap_beta_v_tissue.png"));
    // The colour bar says what it shows, in what unit; the key says what the marks mean,
    // every mark, whether the grid has it or not.
    let svg = dir.join("heatmap_beta_v_tissue.svg");
    let texts = assert_svg(&svg);
    assert_texts(
        &svg,
        &texts,
        &[
            "path error RMS, mm (log scale)",
            "invalid: the controller refused the configuration",
            "fault: the run stopped on an error",
            "diverged: error above 1 mm, end not reached",
            "unfinished: end not reached in max_duration_s",
            "I",
            "F",
            "D",
            "U",
        ],
    );
    // The two invalid cells are marked on the grid, and the key has its own `I`.
    assert_eq!(texts.iter().filter(|t| *t == "I").count(), 3, "{texts:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A key made by `key new`, given with `--key-file`: serial and CAN give the direct
/// bits; a bad key file is refused by name; `key bin` writes the 32-byte key page.
#[test]
fn a_key_file_on_every_link() {
    let dir = temp_dir("keys");
    let made = host_sim(&["key", "new"]);
    assert!(made.status.success());
    let hex = String::from_utf8(made.stdout).unwrap();
    assert_eq!(hex.trim().len(), 64);
    let key = dir.join("link.key");
    std::fs::write(&key, &hex).unwrap();
    let direct = json(&host_sim(&["run", "--link", "direct", "--json"]));
    for link in ["serial", "can"] {
        let r = json(&host_sim(&["run", "--link", link, "--key-file", key.to_str().unwrap(), "--json"]));
        assert_eq!(r["twist_digest"], direct["twist_digest"], "{link}");
    }
    let page = dir.join("key.bin");
    let out = host_sim(&["key", "bin", "--key-file", key.to_str().unwrap(), "--out", page.to_str().unwrap()]);
    assert!(out.status.success());
    let bytes = std::fs::read(&page).unwrap();
    let back: String = bytes.iter().map(|b| format!("{b:02x}")).collect();
    assert_eq!(back, hex.trim());
    std::fs::write(&key, "not a key").unwrap();
    let bad = host_sim(&["run", "--link", "serial", "--key-file", key.to_str().unwrap()]);
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("link.key") && err.contains("64 hexadecimal"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The exit status says how a run ended, and bad input is refused before anything
/// runs, the field named: 0 the end reached; 2 bad input; 3 the end not reached (out of
/// `max_duration_s`, or stalled: a path that turns back towards R stops the tip at the
/// turning point); 4 a fault (a tool pointing away from R is refused at the first step).
#[test]
fn the_exit_status_says_how_the_run_ended() {
    let dir = temp_dir("exit");
    let paper = String::from_utf8(host_sim(&["scenario", "print", "paper"]).stdout).unwrap();
    let run = |name: &str, text: &str, extra: &[&str]| {
        let file = dir.join(format!("{name}.toml"));
        std::fs::write(&file, text).unwrap();
        let mut args = vec!["run", "--scenario", file.to_str().unwrap()];
        args.extend_from_slice(extra);
        let out = host_sim(&args);
        (out.status.code(), String::from_utf8_lossy(&out.stderr).into_owned(), out.stdout)
    };
    let edit = |from: &str, to: &str| {
        assert_eq!(paper.matches(from).count(), 1, "{from}");
        paper.replacen(from, to, 1)
    };
    let (code, _, stdout) = run("plain", &paper, &["--json"]);
    assert_eq!(code, Some(0));
    let r: serde_json::Value = serde_json::from_slice(&stdout).unwrap();
    assert_eq!(r["outcome"], "reached");

    for (from, to, field) in [
        ("helix_turns = 3.0", "helix_turns = -3.0", "path.helix_turns"),
        ("line_length_m = 0.015 ", "line_length_m = -0.015 ", "path.line_length_m"),
        ("sample_step_m = 0.0005 ", "sample_step_m = 0.0 ", "path.sample_step_m"),
        ("sample_step_m = 0.0005 ", "sample_step_m = 1e-7 ", "path.sample_step_m"),
    ] {
        let (code, err, _) = run("bad", &edit(from, to), &[]);
        assert_eq!(code, Some(2), "{to}: {err}");
        assert!(err.contains(field), "{to}: {err}");
    }

    let start = paper.find("kind = \"line-helix\"").unwrap();
    let end = paper.find("[controller]").unwrap();
    let back = format!(
        "{}kind = \"waypoints\"\nwaypoints_m = [[0.0, 0.0, 0.0], [0.0, 0.01, 0.0], [0.0, 0.0001, 0.0]]\nstep_m = 0.0005\n\n{}",
        &paper[..start],
        &paper[end..]
    );
    let (code, err, stdout) = run("back", &back, &["--json"]);
    assert_eq!(code, Some(3), "{err}");
    assert!(err.contains("stalled at") && err.contains("arc length"), "{err}");
    let r: serde_json::Value = serde_json::from_slice(&stdout).unwrap();
    assert_eq!(r["outcome"], "stalled");
    assert!(r["stalled"].as_str().unwrap().contains("stall_after_s"), "{r}");

    let (code, err, _) = run("short", &edit("max_duration_s = 1000.0", "max_duration_s = 50.0"), &[]);
    assert_eq!(code, Some(3), "{err}");
    assert!(err.contains("did not reach the end of the path in max_duration_s = 50 s"), "{err}");

    let away = edit("orientation_wxyz = [", "orientation_wxyz = [1.0, 0.0, 0.0, 0.0]   # was [");
    let (code, err, _) = run("away", &away, &[]);
    assert_eq!(code, Some(4), "{err}");
    assert!(err.contains("fault") && err.contains("points away"), "{err}");

    // Refused before the run: an output directory that cannot be made, link faults with
    // no link, a firmware file that is not there.
    let (code, err, stdout) = run("out", &paper, &["--out", "/proc/no/such/dir"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--out /proc/no/such/dir") && stdout.is_empty(), "{err}");
    let faulty = paper.replacen("loss_probability = 0.0", "loss_probability = 0.1", 1).replacen(
        "kind = \"direct\"",
        "kind = \"serial\"",
        1,
    );
    let (code, err, _) = run("faulty", &faulty, &["--link", "direct"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("link faults"), "{err}");
    let no_retries = faulty.replacen("retries = 3 ", "retries = 0 ", 1);
    assert!(no_retries.contains("retries = 0 "));
    let (code, err, _) = run("no-retries", &no_retries, &[]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("link.retries: must be at least 1"), "{err}");
    let out = host_sim(&["run", "--seed", "-1"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("invalid value '-1' for '--seed"));
    let started = std::time::Instant::now();
    let out = host_sim(&["hil", "--qemu", "--ts", "0"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("period_s"), "{out:?}");
    assert!(started.elapsed().as_secs() < 5, "refused before building or booting anything");
    let out = Command::new(env!("CARGO_BIN_EXE_host-sim")).env("PATH", "/nonexistent").args(["hil", "--qemu"]).output();
    let out = out.unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("flip-link, the firmware's linker, is not installed"));
    let out = host_sim(&["hil", "--qemu", "--elf", "/nonexistent/rcm.elf"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--elf /nonexistent/rcm.elf: no such file"));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A grid that means nothing is refused before any run (exit status 2): a parameter
/// the scenario does not have, the same parameter on both axes, a negative noise.
#[test]
fn a_meaningless_sweep_is_refused() {
    let dir = temp_dir("badsweep");
    let out_dir = dir.join("out");
    for (x, y, expect) in [
        ("estimator_gain=0.1:0.5:2", "beta=-20:-5:2", "no [controller.estimator]"),
        ("beta=-20:-5:2", "beta=-10:-1:2", "both sweep `beta`"),
        ("position_noise=-1e-4:1e-4:3", "beta=-20:-5:2", "position_noise -0.0001 m"),
        ("incision_amplitude=0:0.01:2", "beta=-20:-5:2", "no [incision_motion]"),
    ] {
        let out = host_sim(&["sweep", "--x", x, "--y", y, "--out", out_dir.to_str().unwrap(), "--quiet"]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{x} {y}: {err}");
        assert!(err.contains(expect), "{x} {y}: {err}");
        assert!(!out_dir.exists(), "nothing written");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The readable report says how the run ended and what the retraction did: before, a
/// retraction run printed "reached end: NO" and nothing about the retraction, though it
/// had ended as asked (exit status 0).
#[test]
fn the_readable_report_shows_the_outcome_and_the_retraction() {
    let out = host_sim(&["run", "--retract-at-s", "120"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("  outcome: reached\n"), "{text}");
    let line = text.lines().find(|l| l.starts_with("  retraction: asked at 120.0 s")).expect("a retraction line");
    assert!(line.contains("retracted: yes") && line.contains("tip outside R: 5.000 mm"), "{line}");
    assert!(text.contains("  retraction (") && text.contains("samples)\n  RCM error (R to tool axis)"), "{text}");
    // A run without one has no retraction lines, and says it reached the end.
    let plain = String::from_utf8(host_sim(&["run"]).stdout).unwrap();
    assert!(plain.contains("  outcome: reached\n") && !plain.contains("retraction"), "{plain}");
}

/// `hil --can IFACE` names the interface it could not open and how to bring one up (this
/// machine has no CAN interface, not even `vcan`), and runs nothing.
#[test]
fn hil_over_socketcan_names_a_missing_interface() {
    let out = host_sim(&["hil", "--can", "rcmnocan0", "--key-file", "/dev/null"]);
    let err = String::from_utf8_lossy(&out.stderr);
    // A key file that holds no key is refused first (bad input), before the bus is opened.
    assert_eq!(out.status.code(), Some(2), "{err}");
    let key = temp_dir("can").join("k.key");
    std::fs::write(&key, "11".repeat(32)).unwrap();
    let out = host_sim(&["hil", "--can", "rcmnocan0", "--key-file", key.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(4), "{err}");
    assert!(
        err.contains("cannot open the CAN interface rcmnocan0") && err.contains("ip link set rcmnocan0 up"),
        "{err}"
    );
    assert!(out.stdout.is_empty());
}

/// `run --poses-out FILE`: every pose the controller was given, exactly as sent (each
/// `f32` as the shortest decimal of its `f64`); replayed through the firmware on the
/// in-process serial link they give the run's `twist_digest`.
#[test]
fn the_poses_written_replay_to_the_runs_digest() {
    use std::hash::Hasher;
    let dir = temp_dir("poses");
    let file = dir.join("poses.csv");
    let out = host_sim(&[
        "run",
        "--scenario",
        "polyline",
        "--v-tissue",
        "0.005",
        "--link",
        "serial",
        "--json",
        "--poses-out",
        file.to_str().unwrap(),
    ]);
    let report = json(&out);
    let text = std::fs::read_to_string(&file).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next().unwrap().split(',').collect::<Vec<_>>(), host_sim::analysis::output::POSES_HEADER);
    let exact = |s: &str| {
        let x = s.parse::<f64>().unwrap() as f32;
        assert_eq!(format!("{}", f64::from(x)), s, "not an f32's exact value");
        x
    };
    let poses: Vec<protocol::PoseMsg> = lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            assert_eq!(f.len(), 14, "{l}");
            assert!(f[10..].iter().all(|c| c.is_empty()), "R is fixed here: {l}");
            protocol::PoseMsg {
                seq: f[0].parse().unwrap(),
                t_us: f[1].parse().unwrap(),
                age_us: f[2].parse().unwrap(),
                position_m: [exact(f[3]), exact(f[4]), exact(f[5])],
                orientation_wxyz: [exact(f[6]), exact(f[7]), exact(f[8]), exact(f[9])],
                incision: None,
            }
        })
        .collect();
    assert!(poses.len() > 700, "{}", poses.len());
    let scenario = host_sim::scenarios::scenario::Scenario::built_in("polyline").unwrap().with(None, None, Some(0.005));
    let points = scenario.path.points().unwrap();
    let mut s = rcm_host::session::Session::connect(rcm_host::session::LinkKind::Serial).unwrap();
    s.open(&rcm_host::session::configure_message(&scenario.config, &scenario.supervision), &points).unwrap();
    let mut digest = fnv::FnvHasher::default();
    for p in poses {
        let r = s.pose(p).unwrap();
        for c in r.twist.v_ee.iter().chain(&r.twist.w_ee) {
            digest.write(&c.to_le_bytes());
        }
    }
    assert_eq!(format!("{:016x}", digest.finish()), report["twist_digest"].as_str().unwrap());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `host-sim device`: the firmware in its process on a TCP connection to a host that
/// listens; a session with it (the handshake, `GetStatus`, `Shutdown` and its `Report`),
/// then exit status 0. Without a key it refuses to start (status 2).
#[test]
fn the_device_serves_one_session_on_a_socket() {
    let no_key = Command::new(env!("CARGO_BIN_EXE_host-sim"))
        .args(["device", "--connect", "127.0.0.1:9"])
        .env_remove(rcm_host::keys::KEY_ENV)
        .output()
        .unwrap();
    assert_eq!(no_key.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&no_key.stderr).contains("--key-file"), "{no_key:?}");

    let dir = temp_dir("device");
    let key = rcm_host::keys::random_key();
    let key_file = dir.join("device.key");
    std::fs::write(&key_file, rcm_host::keys::to_hex(&key)).unwrap();
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap().to_string();
    let mut device = Command::new(env!("CARGO_BIN_EXE_host-sim"))
        .args(["device", "--connect", &addr, "--key-file", key_file.to_str().unwrap()])
        .spawn()
        .unwrap();
    let (stream, _) = listener.accept().unwrap();
    stream.set_read_timeout(Some(std::time::Duration::from_millis(20))).unwrap();
    let wire = rcm_host::remote::RemoteWire::new(stream, std::time::Duration::from_secs(5), key);
    let mut s = rcm_host::session::Session::attach_booting(Box::new(wire)).unwrap();
    s.request(&protocol::HostMessage::Hello(protocol::HELLO), protocol::What::Hello).unwrap();
    assert_eq!(s.status().map(|m| m.state), Ok(protocol::State::Idle));
    assert!(s.shutdown().is_some(), "a Report after Shutdown");
    assert_eq!(device.wait().unwrap().code(), Some(0));
    std::fs::remove_dir_all(&dir).unwrap();
}
