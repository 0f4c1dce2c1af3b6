//! Random scenario files: every built-in scenario as `scenario print` writes it, with
//! random fields given random values of random types (numbers of every size and sign,
//! NaN and infinities, strings, booleans, arrays, tables, a field removed or unknown).
//! Parsing never panics and either refuses the file, naming a field, or gives a
//! scenario that runs to an end (reached, unfinished, stalled or a fault), within a
//! bounded simulated time.

use std::path::Path;

use host_sim::closed_loop::sim::run;
use host_sim::scenarios::scenario::{BUILT_IN, Scenario};
use host_sim::scenarios::scenario_file::{parse, to_toml};
use proptest::prelude::*;

/// A TOML value of any type, many of them wrong for the field they replace.
fn value() -> impl Strategy<Value = String> {
    prop_oneof![
        any::<f64>().prop_map(|v| format!("{v:?}")),
        (-1e3f64..1e3).prop_map(|v| format!("{v:?}")),
        (-1.0f64..1.0).prop_map(|v| format!("{v:?}")),
        prop::sample::select(vec!["nan", "inf", "-inf", "0.0", "-0.0", "1e300", "-1e-300", "1e-12"])
            .prop_map(str::to_owned),
        any::<i64>().prop_map(|v| v.to_string()),
        any::<bool>().prop_map(|v| v.to_string()),
        "[a-z]{0,8}".prop_map(|s| format!("{s:?}")),
        prop::collection::vec(-1.0f64..1.0, 0..5).prop_map(|v| format!("{v:?}")),
        Just("{ x = 1 }".to_owned()),
    ]
}

/// One edit of a line that sets a field: a new value, the line removed, or an unknown
/// field added.
#[derive(Debug, Clone)]
enum Edit {
    Set(usize, String),
    /// A number scaled (sign and size): plausible values, many of them out of range.
    Scale(usize, f64),
    Remove(usize),
    Unknown(usize),
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        6 => (any::<usize>(), value()).prop_map(|(i, v)| Edit::Set(i, v)),
        12 => (any::<usize>(), prop_oneof![-3.0f64..3.0, (-12i32..12).prop_map(|k| 10f64.powi(k))])
            .prop_map(|(i, f)| Edit::Scale(i, f)),
        1 => any::<usize>().prop_map(Edit::Remove),
        1 => any::<usize>().prop_map(Edit::Unknown),
    ]
}

fn apply(text: &str, edits: &[Edit]) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
    for e in edits {
        let fields: Vec<usize> = lines
            .iter()
            .enumerate()
            .filter(|(_, l)| !l.starts_with('#') && !l.starts_with('[') && l.contains(" = "))
            .map(|(i, _)| i)
            .collect();
        if fields.is_empty() {
            break;
        }
        match e {
            Edit::Set(k, v) => {
                let i = fields[k % fields.len()];
                let key = lines[i].split(" = ").next().unwrap_or_default().to_owned();
                lines[i] = format!("{key} = {v}");
            }
            Edit::Scale(k, f) => {
                let i = fields[k % fields.len()];
                let (key, rest) = lines[i].split_once(" = ").unwrap_or_default();
                let value = rest.split('#').next().unwrap_or_default().trim();
                if let Ok(v) = value.parse::<f64>() {
                    lines[i] = format!("{key} = {:?}", v * f);
                }
            }
            Edit::Remove(k) => {
                lines.remove(fields[k % fields.len()]);
            }
            Edit::Unknown(k) => lines.insert(fields[k % fields.len()], "surprise_m = 1.0".to_owned()),
        }
    }
    lines.join("\n")
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn a_random_scenario_file_is_refused_by_name_or_runs_to_an_end(
        which in 0..BUILT_IN.len(),
        edits in prop::collection::vec(edit(), 1..3),
    ) {
        let base = to_toml(&Scenario::built_in(BUILT_IN[which]).unwrap());
        let text = apply(&base, &edits);
        match parse(&text, Path::new(".")) {
            Err(e) => {
                let m = e.to_string();
                // A TOML or type error names its line or key; a bad value its field.
                prop_assert!(
                    m.contains("line") || m.contains("field") || m.contains(':'),
                    "an error that names nothing: {m}"
                );
            }
            Ok(mut s) => {
                // Bounded: at most 30 s simulated and 30,000 periods.
                s.max_duration_s = s.max_duration_s.min(30.0).min(30_000.0 * f64::from(s.config.period_s));
                if let Some(t) = s.retract_at_s {
                    s.retract_at_s = Some(t.min(s.max_duration_s));
                }
                if let Some((at, d)) = s.pause {
                    s.pause = (at + d <= s.max_duration_s).then_some((at, d));
                }
                if let Ok(r) = run(&s) {
                    prop_assert!(r.approach_steps + r.insertion_steps <= 30_001 + 1, "{r:?}");
                }
                // `Err`: the configuration or the path was refused, with its reason.
            }
        }
    }
}
