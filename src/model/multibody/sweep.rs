//! Grids of multibody operating points (speeds × torques × parameter
//! values), their split into shards, and the CSV/JSON rows. Pure: the
//! parallel runner and the files live in the CLI. A point's result depends
//! only on its parameters, so a grid gives the same bits however it is
//! split over threads or shards.

use serde::{Deserialize, Serialize};

use super::error::MultibodyError;
use super::{MultibodyParams, PointResult};

/// A parameter a grid may vary besides speed and torque.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SweepParam {
    /// Torsional damper c_rz, N·m·s/rad.
    CRz,
    /// Link damping c_tx, N·s/m.
    CTx,
    /// Contact damping c_c, N·s/m.
    CC,
    /// Roller–tooth friction coefficient μ.
    Mu,
    /// Friction regularisation speed v_s, m/s.
    VS,
    /// Centre distance, mm.
    CentreDistanceMm,
    /// Links in the chain (a whole number, 20 to 100 000).
    Links,
    /// Tooth-side angle α of the driving sprocket, degrees.
    Alpha1Deg,
    /// The IMPACT damping ramp depth d, in mm (not in the seed).
    DMm,
}

impl SweepParam {
    /// Every parameter with its command-line and CSV name.
    pub const ALL: [(&'static str, SweepParam); 9] = [
        ("c_rz", SweepParam::CRz),
        ("c_tx", SweepParam::CTx),
        ("c_c", SweepParam::CC),
        ("mu", SweepParam::Mu),
        ("v_s", SweepParam::VS),
        ("centre_mm", SweepParam::CentreDistanceMm),
        ("links", SweepParam::Links),
        ("alpha1_deg", SweepParam::Alpha1Deg),
        ("d_mm", SweepParam::DMm),
    ];

    /// The parameter's command-line and CSV name.
    pub fn name(self) -> &'static str {
        Self::ALL
            .iter()
            .find(|(_, p)| *p == self)
            .map_or("?", |(n, _)| n)
    }

    /// The parameter a command-line name stands for, if any.
    pub fn parse(s: &str) -> Option<SweepParam> {
        Self::ALL.iter().find(|(n, _)| *n == s).map(|(_, p)| *p)
    }

    /// Sets the parameter to `v` in `p` (millimetres converted to m); refuses a
    /// link count that is not a whole number in range.
    pub fn apply(self, p: &mut MultibodyParams, v: f64) -> Result<(), MultibodyError> {
        match self {
            SweepParam::CRz => p.c_rz_nms_per_rad = v,
            SweepParam::CTx => p.c_tx_ns_per_m = v,
            SweepParam::CC => p.c_c_ns_per_m = v,
            SweepParam::Mu => p.mu = v,
            SweepParam::VS => p.v_s_m_s = v,
            SweepParam::CentreDistanceMm => p.centre_distance_m = v * 1e-3,
            SweepParam::Links => {
                if v.fract() != 0.0 || !(20.0..=100_000.0).contains(&v) {
                    return Err(MultibodyError::Parameter {
                        name: "links",
                        value: v,
                        expected: "a whole, even number of links >= 20".into(),
                    });
                }
                p.links = v as u32;
            }
            SweepParam::Alpha1Deg => p.alpha_deg[0] = v,
            SweepParam::DMm => p.d_m = v * 1e-3,
        }
        Ok(())
    }
}

/// One grid point, in the grid's fixed order.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GridPoint {
    /// Position in the unsharded grid, from 0.
    pub index: usize,
    /// Input sprocket speed, rpm.
    pub speed_rpm: f64,
    /// Torque, N·m: the drive's under the seed preset, the brake's under the reference-rig preset.
    pub torque_nm: f64,
    /// (parameter, value) per varied parameter.
    pub values: Vec<(SweepParam, f64)>,
}

/// speeds × torques × each parameter's values; the last axis varies fastest.
pub fn grid(speeds: &[f64], torques: &[f64], params: &[(SweepParam, Vec<f64>)]) -> Vec<GridPoint> {
    let mut combos: Vec<Vec<(SweepParam, f64)>> = vec![Vec::new()];
    for (p, vals) in params {
        let mut next = Vec::with_capacity(combos.len() * vals.len());
        for c in &combos {
            for &v in vals {
                let mut c2 = c.clone();
                c2.push((*p, v));
                next.push(c2);
            }
        }
        combos = next;
    }
    let mut out = Vec::new();
    for &s in speeds {
        for &t in torques {
            for c in &combos {
                out.push(GridPoint {
                    index: out.len(),
                    speed_rpm: s,
                    torque_nm: t,
                    values: c.clone(),
                });
            }
        }
    }
    out
}

/// Shard K of N (1-based): every point whose index ≡ K−1 (mod N), so the
/// shards' costs stay even when cost grows along an axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// This shard's number K, 1-based.
    pub k: usize,
    /// Number of shards N.
    pub n: usize,
}

impl Shard {
    /// Parses `K/N` (1 ≤ K ≤ N), with a message naming `--shard` when it is not.
    pub fn parse(s: &str) -> Result<Shard, String> {
        let (a, b) = s
            .split_once('/')
            .ok_or_else(|| format!("--shard '{s}': expected K/N, e.g. 2/8"))?;
        let k: usize = a
            .trim()
            .parse()
            .map_err(|_| format!("--shard '{s}': K '{a}' is not a whole number"))?;
        let n: usize = b
            .trim()
            .parse()
            .map_err(|_| format!("--shard '{s}': N '{b}' is not a whole number"))?;
        if n == 0 || k == 0 || k > n {
            return Err(format!("--shard '{s}': expected 1 <= K <= N"));
        }
        Ok(Shard { k, n })
    }

    /// The points of this shard.
    pub fn select(self, points: Vec<GridPoint>) -> Vec<GridPoint> {
        points
            .into_iter()
            .filter(|p| p.index % self.n == self.k - 1)
            .collect()
    }
}

/// One result row: the point and what the model made of it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Row {
    /// The grid point.
    pub point: GridPoint,
    /// What the model made of it.
    pub result: PointResult,
}

/// CSV columns after the varied parameters.
const RESULT_COLUMNS: [&str; 20] = [
    // The name an efficiency map reads: a speeds × torques CSV of this
    // model is also an `EfficiencyMap`.
    "efficiency_percent",
    "power_in_w",
    "power_out_w",
    "loss_rotation_w",
    "loss_longitudinal_w",
    "loss_contact_damping_w",
    "loss_friction_w",
    "loss_pin_friction_w",
    "loss_bush_friction_w",
    "ledger_residual",
    "tight_tension_n",
    "slack_tension_n",
    "speed_in_rpm_mean",
    "speed_out_rpm_mean",
    "torque_in_nm_mean",
    "torque_out_nm_mean",
    "dt_s",
    "settle_s",
    "link_model",
    "integrator",
];

/// The CSV header's fields for a grid varying `params`.
fn header_fields(params: &[SweepParam]) -> Vec<&'static str> {
    let mut h = vec!["index", "speed_rpm", "torque_nm"];
    h.extend(params.iter().map(|p| p.name()));
    h.extend(RESULT_COLUMNS);
    h
}

/// One row's fields. Floats in Rust's shortest round-trip form, so the
/// text is a function of the bits.
fn row_fields(r: &Row) -> Vec<String> {
    let mut f = vec![
        r.point.index.to_string(),
        r.point.speed_rpm.to_string(),
        r.point.torque_nm.to_string(),
    ];
    f.extend(r.point.values.iter().map(|(_, v)| v.to_string()));
    let x = &r.result;
    let l = &x.losses;
    f.extend(
        [
            x.efficiency * 100.0,
            x.power_in_w,
            x.power_out_w,
            l.rotation_w,
            l.longitudinal_w,
            l.contact_damping_w,
            l.friction_w,
            l.pin_friction_w,
            l.bush_friction_w,
            x.ledger_residual,
            x.mean_tight_tension_n,
            x.mean_slack_tension_n,
            x.mean_speed_in_rpm,
            x.mean_speed_out_rpm,
            x.mean_torque_in_nm,
            x.mean_torque_out_nm,
            x.dt_s,
            x.settle_s,
        ]
        .iter()
        .map(f64::to_string),
    );
    f.push(x.link_model.as_str().to_string());
    f.push(x.integrator.as_str().to_string());
    f
}

/// Records through the `csv` crate into text.
fn csv_text<I, R>(records: I) -> String
where
    I: IntoIterator<Item = R>,
    R: IntoIterator,
    R::Item: AsRef<[u8]>,
{
    let mut w = csv::Writer::from_writer(Vec::new());
    for r in records {
        w.write_record(r).expect("a CSV record into memory");
    }
    String::from_utf8(w.into_inner().expect("a CSV into memory")).expect("the fields are UTF-8")
}

/// A whole CSV (header + rows in index order).
pub fn to_csv(params: &[SweepParam], rows: &[Row]) -> String {
    let header = header_fields(params);
    let mut s = csv_text([header]);
    s.push_str(&csv_text(rows.iter().map(row_fields)));
    s
}

/// JSON: one object per row, in index order.
pub fn to_json(rows: &[Row]) -> String {
    let v: Vec<serde_json::Value> = rows
        .iter()
        .map(|r| {
            let mut o = serde_json::json!({
                "index": r.point.index,
                "speed_rpm": r.point.speed_rpm,
                "torque_nm": r.point.torque_nm,
            });
            for (p, v) in &r.point.values {
                o[p.name()] = serde_json::json!(v);
            }
            o["result"] = serde_json::to_value(&r.result).unwrap_or(serde_json::Value::Null);
            o
        })
        .collect();
    let mut s = serde_json::to_string_pretty(&v).unwrap_or_default();
    s.push('\n');
    s
}

/// Why shard files cannot be merged.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum MergeError {
    /// A shard file that cannot be read as a shard.
    #[error("{file}: {message}")]
    Bad {
        /// The shard file's name.
        file: String,
        /// What is wrong with it.
        message: String,
    },
    /// Shards whose headers or indices do not fit together; what disagrees.
    #[error("shards disagree: {0}")]
    Mismatch(String),
}

/// Merges shard CSVs (each a header plus rows) into the unsharded CSV:
/// one header, rows by index, every index from 0 exactly once. Read and
/// written through the `csv` crate.
pub fn merge_csv(files: &[(String, String)]) -> Result<String, MergeError> {
    let mut header: Option<csv::StringRecord> = None;
    let mut rows: Vec<(usize, csv::StringRecord)> = Vec::new();
    for (name, text) in files {
        let bad = |message: String| MergeError::Bad {
            file: name.clone(),
            message,
        };
        let mut r = csv::ReaderBuilder::new()
            .has_headers(false)
            .from_reader(text.as_bytes());
        let mut records = r.records();
        let h = records
            .next()
            .ok_or_else(|| bad("empty file, expected a multibody CSV header".into()))?
            .map_err(|e| bad(format!("line 1: {e}")))?;
        if h.iter().take(3).collect::<Vec<_>>() != ["index", "speed_rpm", "torque_nm"] {
            return Err(bad(format!(
                "line 1: '{}' is not a multibody CSV header",
                h.iter().collect::<Vec<_>>().join(",")
            )));
        }
        match &header {
            None => header = Some(h),
            Some(first) if *first != h => {
                let join = |r: &csv::StringRecord| r.iter().collect::<Vec<_>>().join(",");
                return Err(MergeError::Mismatch(format!(
                    "{name} has header '{}', expected '{}'",
                    join(&h),
                    join(first)
                )));
            }
            _ => {}
        }
        for (i, rec) in records.enumerate() {
            let rec = rec.map_err(|e| bad(format!("line {}: {e}", i + 2)))?;
            let idx = rec
                .get(0)
                .and_then(|f| f.parse::<usize>().ok())
                .ok_or_else(|| {
                    bad(format!(
                        "line {}: expected an index in the first column",
                        i + 2
                    ))
                })?;
            rows.push((idx, rec));
        }
    }
    rows.sort_by_key(|r| r.0);
    for (want, (got, _)) in rows.iter().enumerate() {
        if *got != want {
            return Err(MergeError::Mismatch(if *got < want {
                format!("point {got} appears twice")
            } else {
                format!("point {want} is missing")
            }));
        }
    }
    Ok(csv_text(header.iter().chain(rows.iter().map(|(_, r)| r))))
}
