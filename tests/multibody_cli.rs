//! `chainrig multibody` from the command line: a grid's CSV is the same
//! bytes for one thread or two, and three shards merged give the unsharded
//! file byte for byte; bad options are refused with the option named; the
//! time-series MCAP reads back, with our reader (the `mcap` crate) and the
//! official Python one, as what Foxglove needs, agrees with the run's JSON
//! result, and carries every field the Foxglove layout in deploy/ plots.

mod support;

use std::collections::{BTreeMap, BTreeSet};
use std::path::PathBuf;
use std::process::Command;

use chainrig::math::filter::{Butterworth, CausalFilter};
use support::cli::interop;

fn chainrig() -> Command {
    Command::new(env!("CARGO_BIN_EXE_chainrig"))
}

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("chainrig-mb-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A cheap grid: 3 speeds of the seed drive, short averaging.
fn grid(extra: &[&str], out: &PathBuf) {
    let mut c = chainrig();
    c.args([
        "multibody",
        "--preset",
        "seed",
        "--speeds",
        "4000,5000,6000",
        "--torques",
        "240",
    ])
    .args(["--average-s", "0.1", "--quiet", "--out"])
    .arg(out)
    .args(extra);
    let o = c.output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// A results file says which model variant made it: the two link models
/// give different figures for the same drive.
#[test]
fn the_csv_and_json_name_the_link_model_and_the_integrator() {
    let d = dir("variant");
    let (csv_out, json_out) = (d.join("rigid.csv"), d.join("rigid.json"));
    grid(&["--link-model", "rigid"], &csv_out);
    let text = std::fs::read_to_string(&csv_out).unwrap();
    let mut rows = csv::Reader::from_reader(text.as_bytes());
    let h = rows.headers().unwrap().clone();
    let at = |name: &str| h.iter().position(|x| x == name).unwrap();
    let (links, integrator) = (at("link_model"), at("integrator"));
    let mut n = 0;
    for r in rows.records() {
        let r = r.unwrap();
        assert_eq!((&r[links], &r[integrator]), ("rigid", "imex"), "{text}");
        n += 1;
    }
    assert_eq!(n, 3);
    grid(&["--link-model", "rigid"], &json_out);
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json_out).unwrap()).unwrap();
    for p in v.as_array().unwrap() {
        assert_eq!(p["result"]["link_model"], "rigid", "{p}");
        assert_eq!(p["result"]["integrator"], "imex", "{p}");
    }
}

#[test]
fn grid_is_identical_for_any_thread_count_and_three_shards_merge_to_it() {
    let d = dir("shards");
    let one = d.join("one.csv");
    let two = d.join("two.csv");
    grid(&["--threads", "1"], &one);
    grid(&["--threads", "2"], &two);
    let a = std::fs::read(&one).unwrap();
    assert_eq!(a, std::fs::read(&two).unwrap(), "1 and 2 threads differ");
    let text = String::from_utf8(a.clone()).unwrap();
    assert_eq!(text.lines().count(), 4, "{text}");
    // η of every point is a plausible seed-drive value.
    let mut rows = csv::Reader::from_reader(text.as_bytes());
    let col = rows
        .headers()
        .unwrap()
        .iter()
        .position(|h| h == "efficiency_percent")
        .unwrap();
    let header = rows.headers().unwrap().clone();
    let named = |h: &str| header.iter().position(|x| x == h).unwrap();
    let (links, integrator) = (named("link_model"), named("integrator"));
    for r in rows.records() {
        let r = r.unwrap();
        let eta: f64 = r[col].parse().unwrap();
        assert!((97.0..99.0).contains(&eta), "η {eta}");
        assert_eq!((&r[links], &r[integrator]), ("point-mass", "imex"));
    }
    let mut shards = Vec::new();
    for k in 1..=3 {
        let p = d.join(format!("shard-{k}.csv"));
        grid(&["--shard", &format!("{k}/3"), "--threads", "1"], &p);
        shards.push(p);
    }
    let merged = d.join("merged.csv");
    // Shards in a scrambled order: the merge sorts by index.
    let o = chainrig()
        .args(["multibody", "merge", "--out"])
        .arg(&merged)
        .args([&shards[2], &shards[0], &shards[1]])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(
        std::fs::read(&merged).unwrap(),
        a,
        "merged shards differ from the unsharded run"
    );

    // A missing shard is named.
    let o = chainrig()
        .args(["multibody", "merge", "--out"])
        .arg(d.join("bad.csv"))
        .args([&shards[0], &shards[2]])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("point 1 is missing"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn bad_options_are_refused_with_the_option_named() {
    let cases: [(&[&str], &str); 7] = [
        (
            &["--mcap", "x.mcap", "--series-hz", "0"],
            "--series-hz 0: expected a positive rate in Hz",
        ),
        (
            &["--mcap", "x.mcap", "--series-hz", "1e9"],
            "series.sample_hz",
        ),
        (&["--shard", "4/3"], "--shard '4/3': expected 1 <= K <= N"),
        (&["--shard", "x"], "--shard 'x': expected K/N"),
        (&["--param", "q=1"], "unknown parameter 'q'"),
        (
            &["--out", "x.txt"],
            "expected a file ending in .csv or .json",
        ),
        (&["--dt-s", "1e-3"], "is unstable: k_c_si limits the step"),
    ];
    for (args, want) in cases {
        let o = chainrig()
            .args(["multibody", "--quiet"])
            .args(args)
            .output()
            .unwrap();
        assert!(!o.status.success(), "{args:?} succeeded");
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(e.contains(want), "{args:?}: {e}");
    }
}

#[test]
fn the_report_draws_the_multibody_model_beside_zhang_tak_and_says_what_it_carries() {
    let d = dir("report");
    // A multibody CSV as `chainrig multibody --preset reference-rig` writes
    // it (its columns; values from such a run at 40–80 rpm, 5 and 9 N·m).
    let table = d.join("rig-multibody.csv");
    let mut csv = String::from("index,speed_rpm,torque_nm,efficiency_percent,power_in_w\n");
    for (i, (n, t, e)) in [
        (40, 5, 99.254),
        (40, 9, 99.259),
        (60, 5, 99.243),
        (60, 9, 99.252),
        (80, 5, 99.244),
        (80, 9, 99.250),
    ]
    .iter()
    .enumerate()
    {
        csv.push_str(&format!("{i},{n},{t},{e},0\n"));
    }
    std::fs::write(&table, csv).unwrap();
    let fixture = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fixtures/torque-sweep.mcap");
    let out = d.join("out");
    let o = chainrig()
        .arg("report")
        .arg(&fixture)
        .args(["--model-kind", "multibody", "--model-table"])
        .arg(&table)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(
        html.contains("multibody model γ = 0° (rig-multibody.csv)"),
        "no multibody curve"
    );
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        md.contains("sides with the `per-revolution` preset"),
        "{md}"
    );
    // kind = multibody without its predictions is refused with the fix named.
    let o = chainrig()
        .arg("report")
        .arg(&fixture)
        .args(["--model-kind", "multibody", "--out"])
        .arg(d.join("x"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("needs its predictions: --model-table FILE")
    );
    std::fs::remove_dir_all(&d).ok();
}

/// One recorded channel as our reader sees it.
#[derive(Default)]
struct Channel {
    schema_name: String,
    schema_encoding: String,
    message_encoding: String,
    properties: BTreeMap<String, String>,
    log_times: Vec<u64>,
    rows: Vec<serde_json::Map<String, serde_json::Value>>,
}

impl Channel {
    fn col(&self, key: &str) -> Vec<f64> {
        self.rows.iter().map(|r| r[key].as_f64().unwrap()).collect()
    }
}

fn read_series(path: &std::path::Path) -> BTreeMap<String, Channel> {
    let bytes = std::fs::read(path).unwrap();
    let mut out: BTreeMap<String, Channel> = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let c = out.entry(m.channel.topic.clone()).or_default();
        if c.rows.is_empty() {
            let schema = m.channel.schema.as_ref().expect("a channel without schema");
            c.schema_name = schema.name.clone();
            c.schema_encoding = schema.encoding.clone();
            c.message_encoding = m.channel.message_encoding.clone();
            let doc: serde_json::Value = serde_json::from_slice(&schema.data).unwrap();
            assert_eq!(doc["type"], "object", "{}", m.channel.topic);
            for (k, v) in doc["properties"].as_object().unwrap() {
                c.properties
                    .insert(k.clone(), v["type"].as_str().unwrap().to_string());
            }
        }
        assert_eq!(m.publish_time, m.log_time, "{}", m.channel.topic);
        let row: serde_json::Map<String, serde_json::Value> =
            serde_json::from_slice(&m.data).unwrap();
        c.log_times.push(m.log_time);
        c.rows.push(row);
    }
    out
}

/// The seed drive at two torques, 0.5 s averaged, series at 2 kHz: the
/// MCAP read back two ways and held against the JSON result of the same
/// run.
#[test]
fn the_time_series_mcap_reads_back_for_foxglove_and_agrees_with_the_result() {
    let d = dir("mcap");
    let json_out = d.join("result.json");
    let mcap_out = d.join("series.mcap");
    let series_hz = 2000.0;
    let o = chainrig()
        .args([
            "multibody",
            "--preset",
            "seed",
            "--torques",
            "240,120",
            "--average-s",
            "0.5",
            "--series-hz",
            "2000",
            "--threads",
            "2",
            "--quiet",
            "--out",
        ])
        .arg(&json_out)
        .arg("--mcap")
        .arg(&mcap_out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let results: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json_out).unwrap()).unwrap();
    let results = results.as_array().unwrap();
    assert_eq!(results.len(), 2);
    let series = read_series(&mcap_out);
    let topics: Vec<&String> = series.keys().collect();
    assert_eq!(topics, ["/multibody/point_0", "/multibody/point_1"]);
    // Every field the series is documented to carry (--mcap's help, the
    // issue: span tensions, contact forces, sprocket speeds, η signal).
    let fields: BTreeSet<&str> = [
        "point",
        "t_s",
        "tight_tension_n",
        "slack_tension_n",
        "contact_force_in_n",
        "contact_force_out_n",
        "speed_in_rpm",
        "speed_out_rpm",
        "torque_in_nm",
        "power_in_w",
        "power_out_w",
        "efficiency_pct",
        "efficiency_filtered_pct",
    ]
    .into_iter()
    .collect();
    for (k, (topic, c)) in series.iter().enumerate() {
        // What Foxglove needs to plot JSON: a jsonschema schema, json messages.
        assert_eq!(c.schema_encoding, "jsonschema", "{topic}");
        assert_eq!(c.message_encoding, "json", "{topic}");
        assert_eq!(c.schema_name, "chainrig.MultibodySample", "{topic}");
        let declared: BTreeSet<&str> = c.properties.keys().map(String::as_str).collect();
        assert_eq!(declared, fields, "{topic}: schema properties");
        // Every message: exactly the schema's fields, each of its type.
        for (i, row) in c.rows.iter().enumerate() {
            let keys: BTreeSet<&str> = row.keys().map(String::as_str).collect();
            assert_eq!(keys, fields, "{topic} message {i}");
            for (key, kind) in &c.properties {
                let v = &row[key];
                let ok = match kind.as_str() {
                    "integer" => v.is_u64() || v.is_i64(),
                    "number" => v.is_number(),
                    _ => false,
                };
                assert!(ok, "{topic} message {i}: {key} = {v} is not a {kind}");
            }
            assert_eq!(row["point"].as_u64(), Some(k as u64), "{topic} message {i}");
        }
        // log_time: strictly increasing, and the sample's own time in ns.
        let t_s = c.col("t_s");
        assert_eq!(t_s.len(), c.log_times.len());
        for (i, (log_time, t)) in c.log_times.iter().zip(&t_s).enumerate() {
            if i > 0 {
                assert!(*log_time > c.log_times[i - 1], "{topic} message {i}");
            }
            assert_eq!(*log_time, (t * 1e9).round() as u64, "{topic} message {i}");
        }
        let r = &results[k]["result"];
        let simulated_s = r["simulated_s"].as_f64().unwrap();
        let dt_s = r["dt_s"].as_f64().unwrap();
        // Sample j closes at the first step end at or after j/rate.
        let n = c.rows.len() as f64;
        assert!(
            (n - simulated_s * series_hz).abs() < 1.0,
            "{topic}: {n} samples for {simulated_s} s at {series_hz} Hz"
        );
        for (j, t) in t_s.iter().enumerate() {
            let due = (j + 1) as f64 / series_hz;
            assert!(
                *t >= due - 1e-12 && *t < due + dt_s + 1e-12,
                "{topic} sample {j} at {t} s, due {due} s"
            );
        }

        // η over the averaging window from the series against the run's
        // result (∫P_out/∫P_in over [settle_s, settle_s + average_s]).
        let eta_result = r["efficiency"].as_f64().unwrap();
        let t0 = r["settle_s"].as_f64().unwrap();
        let t1 = t0 + r["average_s"].as_f64().unwrap();
        let p_in = c.col("power_in_w");
        let p_out = c.col("power_out_w");
        let eta: Vec<f64> = c.col("efficiency_pct").iter().map(|e| e / 100.0).collect();
        let filtered: Vec<f64> = c
            .col("efficiency_filtered_pct")
            .iter()
            .map(|e| e / 100.0)
            .collect();
        let start = |j: usize| if j == 0 { 0.0 } else { t_s[j - 1] };
        // Interval energies; samples wholly inside the window, and the (at
        // most two) samples that straddle its ends.
        let e_in: Vec<f64> = (0..t_s.len())
            .map(|j| p_in[j] * (t_s[j] - start(j)))
            .collect();
        let e_out: Vec<f64> = (0..t_s.len())
            .map(|j| p_out[j] * (t_s[j] - start(j)))
            .collect();
        let tol = 0.5 * dt_s;
        let inside: Vec<usize> = (0..t_s.len())
            .filter(|&j| start(j) >= t0 - tol && t_s[j] <= t1 + tol)
            .collect();
        let straddle: Vec<usize> = (0..t_s.len())
            .filter(|&j| {
                (start(j) < t0 - tol && t_s[j] > t0 + tol)
                    || (start(j) < t1 - tol && t_s[j] > t1 + tol)
            })
            .collect();
        assert!(straddle.len() <= 2, "{topic}: {straddle:?}");
        let (a, b) = (inside[0], *inside.last().unwrap());
        assert_eq!(inside.len(), b - a + 1, "{topic}: window not contiguous");
        let sum_in: f64 = inside.iter().map(|&j| e_in[j]).sum();
        let sum_out: f64 = inside.iter().map(|&j| e_out[j]).sum();
        let eta_w = sum_out / sum_in;
        // The result adds the straddling samples' parts inside the window:
        // each part has 0 ≤ e ≤ the sample's energy, so it moves the ratio
        // by at most max(E_out, η·E_in) of that sample over ΣE_in.
        let b_edge: f64 = straddle
            .iter()
            .map(|&j| e_out[j].max(eta_w * e_in[j]))
            .sum::<f64>()
            / sum_in;
        assert!(
            (eta_w - eta_result).abs() <= b_edge,
            "{topic}: series ∫P_out/∫P_in {eta_w} vs result {eta_result}, bound {b_edge:e}"
        );
        // The plain mean of the interval η against that energy-weighted one:
        // |Σ(1/N − w_j)(η_j − c)| ≤ Σ|1/N − w_j||η_j − c|, w_j = E_in,j/ΣE_in.
        let n_w = inside.len() as f64;
        let eta_mean = inside.iter().map(|&j| eta[j]).sum::<f64>() / n_w;
        let b_weight: f64 = inside
            .iter()
            .map(|&j| (1.0 / n_w - e_in[j] / sum_in).abs() * (eta[j] - eta_w).abs())
            .sum();
        assert!(
            (eta_mean - eta_w).abs() <= b_weight + 1e-15,
            "{topic}: mean η {eta_mean} vs weighted {eta_w}, bound {b_weight:e}"
        );
        // The Butterworth's mean over the window against the raw mean. The
        // filter is linear, y = h ∗ x, primed at the first sample (x[n<0] =
        // x[0]), so Σ_a^b y − Σ_a^b x = Σ_k h_k (S_k − S_0) + (Σh − 1)·S_0,
        // S_k = Σ_{n=a−k}^{b−k} x[n]: bounded by Σ|h_k||S_k − S_0| + |Σh − 1||S_0|,
        // with h the filter's own impulse response at this rate.
        let mut f = CausalFilter::new(&Butterworth::lowpass(3, 10.0, series_hz).unwrap());
        let h: Vec<f64> = (0..20_000)
            .map(|k| f.step(if k == 0 { 1.0 } else { 0.0 }))
            .collect();
        let x_ext = |n: isize| eta[n.max(0) as usize];
        let s_k = |k: usize| -> f64 {
            (a as isize - k as isize..=b as isize - k as isize)
                .map(x_ext)
                .sum()
        };
        let s0 = s_k(0);
        // S_k − S_0 by a running difference, one sample in and one out a step.
        let mut diff = 0.0;
        let mut b_filter = 0.0;
        for (k, hk) in h.iter().enumerate() {
            if k > 0 {
                diff += x_ext(a as isize - k as isize) - x_ext(b as isize - k as isize + 1);
            }
            b_filter += hk.abs() * diff.abs();
        }
        b_filter += (h.iter().sum::<f64>() - 1.0).abs() * s0.abs();
        b_filter /= n_w;
        let filtered_mean = inside.iter().map(|&j| filtered[j]).sum::<f64>() / n_w;
        assert!(
            (filtered_mean - eta_mean).abs() <= b_filter + 1e-15,
            "{topic}: filtered mean {filtered_mean} vs raw {eta_mean}, bound {b_filter:e}"
        );
        let total = b_edge + b_weight + b_filter;
        eprintln!(
            "{topic}: result η {:.4} %, series ∫P_out/∫P_in {:.4} % (edge bound {:.1e}), \
             mean η {:.4} % (weight bound {:.1e}), Butterworth mean {:.4} % (filter bound {:.1e}); \
             |Butterworth − result| {:.1e} ≤ {:.1e}",
            eta_result * 100.0,
            eta_w * 100.0,
            b_edge,
            eta_mean * 100.0,
            b_weight,
            filtered_mean * 100.0,
            b_filter,
            (filtered_mean - eta_result).abs(),
            total
        );
        assert!((filtered_mean - eta_result).abs() <= total);
        let _ = s0;
    }

    // The official Python reader sees the same channels, counts and times,
    // validates every message against its schema, and finds no problem.
    let out = interop([std::ffi::OsStr::new("multibody"), mcap_out.as_os_str()]);
    assert!(
        out.status.success(),
        "interop multibody failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let py: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(py["problems"], 0);
    // And with a full JSON Schema validator, against the generated schema.
    let (ok, summary) = support::cli::validate_schemas(std::slice::from_ref(&mcap_out));
    assert!(ok, "{summary:#}");
    for c in series.values() {
        assert_eq!(
            c.schema_name,
            chainrig::model::multibody::SAMPLE_SCHEMA_NAME
        );
    }
    let validated: u64 = summary["topics"]
        .as_object()
        .unwrap()
        .values()
        .map(|t| t["messages"].as_u64().unwrap())
        .sum();
    assert_eq!(
        validated,
        series.values().map(|c| c.rows.len() as u64).sum::<u64>()
    );
    let py_topics = py["topics"].as_array().unwrap();
    assert_eq!(py_topics.len(), series.len());
    for t in py_topics {
        let c = &series[t["topic"].as_str().unwrap()];
        assert_eq!(t["schema_name"], c.schema_name.as_str());
        assert_eq!(t["schema_encoding"], "jsonschema");
        assert_eq!(t["message_encoding"], "json");
        assert_eq!(t["count"].as_u64(), Some(c.rows.len() as u64));
        assert_eq!(t["first_log_time"].as_u64(), c.log_times.first().copied());
        assert_eq!(t["last_log_time"].as_u64(), c.log_times.last().copied());
        let props: BTreeSet<&str> = t["properties"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| p.as_str().unwrap())
            .collect();
        assert_eq!(props, fields);
        let required: BTreeSet<&str> = t["required"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| p.as_str().unwrap())
            .collect();
        assert_eq!(required, fields, "every field is required");
    }

    // The Foxglove layout: every Plot path names a recorded topic and a
    // field of its schema, and it plots what the issue asks for.
    let layout_path =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("deploy/foxglove-multibody.json");
    let layout: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&layout_path).unwrap()).unwrap();
    let mut plotted = BTreeSet::new();
    for (id, panel) in layout["configById"].as_object().unwrap() {
        assert!(id.starts_with("Plot!"), "{id}: only Plot panels");
        for p in panel["paths"].as_array().unwrap() {
            let v = p["value"].as_str().unwrap();
            let (topic, field) = v.split_once('.').unwrap_or((v, ""));
            let c = series
                .get(topic)
                .unwrap_or_else(|| panic!("{id}: {v}: topic {topic} is not recorded"));
            assert!(
                c.properties.get(field).is_some_and(|t| t == "number"),
                "{id}: {v}: {field} is not a number field of the schema"
            );
            plotted.insert(field.to_string());
        }
    }
    for want in [
        "tight_tension_n",
        "slack_tension_n",
        "speed_in_rpm",
        "speed_out_rpm",
        "efficiency_pct",
        "efficiency_filtered_pct",
    ] {
        assert!(plotted.contains(want), "the layout does not plot {want}");
    }
    // Each panel placed in the layout tree is a configured one, and back.
    fn leaves(v: &serde_json::Value, out: &mut BTreeSet<String>) {
        match v {
            serde_json::Value::String(s) => {
                out.insert(s.clone());
            }
            serde_json::Value::Object(o) => {
                leaves(&o["first"], out);
                leaves(&o["second"], out);
            }
            other => panic!("layout node {other}"),
        }
    }
    let mut placed = BTreeSet::new();
    leaves(&layout["layout"], &mut placed);
    let configured: BTreeSet<String> = layout["configById"]
        .as_object()
        .unwrap()
        .keys()
        .cloned()
        .collect();
    assert_eq!(placed, configured);
    std::fs::remove_dir_all(&d).ok();
}
