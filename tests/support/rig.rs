//! The reference rig with a plan of the test's choosing: one [`Plan`]
//! builder with the reference config underneath, calibrations, simulated
//! recordings, and the directory the daemon and rig-sim run from.

use std::path::{Path, PathBuf};

use chainrig::config::{BearingCalibration, LoadedCalibration, LoadedConfig, RigConfig};
use chainrig::core::calibration::DragPoints;
use chainrig::core::dbc::DecodeTable;
use chainrig::io::mcap::WriterOptions;
use chainrig::math::bearing_fit::BearingFit;
use chainrig::math::units::rpm_to_rad_s;
use chainrig::sim::rig::{DragLaw, Truth, TruthReport};
use chainrig::sim::simulate::simulate_to_mcap;
use chainrig::testing::{canopen_config_path, exact_calibration, reference_config_path};

/// The transducer rate of most tests: fast to simulate, enough to measure.
pub const RATE_HZ: f64 = 200.0;

pub fn reference() -> LoadedConfig {
    chainrig::io::config_files::load_config(&reference_config_path())
        .expect("the reference config loads")
}

/// `rig-configs/canopen-rig.toml`: the same stand with CANopen hardware.
pub fn canopen() -> LoadedConfig {
    chainrig::io::config_files::load_config(&canopen_config_path())
        .expect("the CANopen config loads")
}

/// What a test varies of the reference rig's plan. Take the fields a test
/// does not care about from [`SMALL`] or [`SHORT`] (`..SMALL`).
#[derive(Clone, Copy, Debug)]
pub struct Plan {
    pub speeds: &'static [f64],
    pub torques: &'static [f64],
    pub offsets: &'static [f64],
    pub repeats: u32,
    pub run_length_s: f64,
    pub rate_hz: f64,
    /// Tare 1 s, steady-state settling 1 s, plan settling 0.5 s: plans the
    /// sequencer runs in time (simulated or real) would otherwise spend
    /// most of it waiting.
    pub short_settling: bool,
}

/// Both sweeps of the paper, thinned: 3 speeds × 2 torques × 2 offsets.
pub const SMALL: Plan = Plan {
    speeds: &[40.0, 60.0, 80.0],
    torques: &[5.0, 9.0],
    offsets: &[0.0, 2.0],
    repeats: 3,
    run_length_s: 2.0,
    rate_hz: RATE_HZ,
    short_settling: false,
};

/// What the sequencer runs, in memory or on vcan: 2 conditions × 2
/// repeats × 2 s.
pub const SHORT: Plan = Plan {
    speeds: &[40.0, 60.0],
    torques: &[5.0],
    offsets: &[0.0],
    repeats: 2,
    run_length_s: 2.0,
    rate_hz: RATE_HZ,
    short_settling: true,
};

impl Plan {
    /// The reference config with this plan; `edit` may change it further
    /// (another chain, limits, the calibration plan). The text is written
    /// again from the result, so a recording attaches the config the rig ran.
    pub fn config(&self, edit: impl FnOnce(&mut RigConfig)) -> LoadedConfig {
        self.config_of(reference(), edit)
    }

    /// This plan on the CANopen rig's config.
    pub fn canopen(&self, edit: impl FnOnce(&mut RigConfig)) -> LoadedConfig {
        self.config_of(canopen(), edit)
    }

    fn config_of(
        &self,
        mut loaded: LoadedConfig,
        edit: impl FnOnce(&mut RigConfig),
    ) -> LoadedConfig {
        let c = &mut loaded.config;
        c.plan.speeds_rpm = self.speeds.to_vec();
        c.plan.torques_nm = self.torques.to_vec();
        c.plan.offsets_deg = self.offsets.to_vec();
        c.plan.repeats = self.repeats;
        c.plan.run_length_s = self.run_length_s;
        c.can.transducer_rate_hz = self.rate_hz;
        if self.short_settling {
            c.tare.duration_s = 1.0;
            c.steady.settle_s = 1.0;
            c.plan.settle_s = 0.5;
        }
        edit(c);
        loaded.text = toml::to_string(&loaded.config).unwrap();
        loaded
    }

    pub fn loaded(&self) -> LoadedConfig {
        self.config(|_| {})
    }

    /// With the calibration that equals `truth`'s drag laws, so that
    /// bearing error is out of the way.
    pub fn calibrated(&self, truth: &Truth) -> LoadedConfig {
        with_calibration(
            self.loaded(),
            Some(exact_calibration(truth, "reference-rig")),
        )
    }

    /// [`calibrated`](Self::calibrated) on the CANopen rig.
    pub fn canopen_calibrated(&self, truth: &Truth) -> LoadedConfig {
        with_calibration(
            self.canopen(|_| {}),
            Some(exact_calibration(truth, "canopen-rig")),
        )
    }

    /// `dir` (fresh) made into what the daemon and rig-sim run from: this
    /// plan's config as `rig.toml` with the reference DBC and bearings
    /// beside it, and the control token read from the file `token`, which
    /// holds `token_text`.
    pub fn rig_dir(
        &self,
        dir: PathBuf,
        token_text: &str,
        edit: impl FnOnce(&mut RigConfig),
    ) -> RigDir {
        self.dir_of("reference-rig", dir, token_text, edit)
    }

    /// [`rig_dir`](Self::rig_dir) for the CANopen rig (`canopen-rig.toml`).
    pub fn canopen_rig_dir(
        &self,
        dir: PathBuf,
        token_text: &str,
        edit: impl FnOnce(&mut RigConfig),
    ) -> RigDir {
        self.dir_of("canopen-rig", dir, token_text, edit)
    }

    fn dir_of(
        &self,
        rig: &str,
        dir: PathBuf,
        token_text: &str,
        edit: impl FnOnce(&mut RigConfig),
    ) -> RigDir {
        let src = reference_config_path();
        let src_dir = src.parent().unwrap();
        for f in [format!("{rig}.dbc"), format!("{rig}-bearings.toml")] {
            std::fs::copy(src_dir.join(&f), dir.join(&f)).unwrap();
        }
        let base = if rig == "canopen-rig" {
            canopen()
        } else {
            reference()
        };
        let loaded = self.config_of(base, |c| {
            c.daemon.token_file = Some("token".into());
            edit(c);
        });
        let config = dir.join("rig.toml");
        std::fs::write(&config, &loaded.text).unwrap();
        std::fs::write(dir.join("token"), token_text).unwrap();
        // The daemon refuses a token others can read.
        std::fs::set_permissions(
            dir.join("token"),
            std::os::unix::fs::PermissionsExt::from_mode(0o600),
        )
        .unwrap();
        RigDir {
            table: DecodeTable::from_dbc_str(&loaded.dbc_text, "dbc").unwrap(),
            data: dir.join("data"),
            dir,
            config,
        }
    }
}

/// A directory with a rig config, its DBC, bearings and token; the daemon
/// records into `data` and logs beside the config.
pub struct RigDir {
    pub dir: PathBuf,
    pub config: PathBuf,
    pub data: PathBuf,
    pub table: DecodeTable,
}

/// `cal` in force instead of the reference rig's own (none: uncorrected).
pub fn with_calibration(mut loaded: LoadedConfig, cal: Option<BearingCalibration>) -> LoadedConfig {
    loaded.bearings = cal.map(|calibration| LoadedCalibration {
        name: "test-bearings.toml".into(),
        text: calibration.to_toml_string(),
        calibration,
    });
    loaded
}

/// Record a simulated campaign to `path`.
pub fn record(loaded: &LoadedConfig, truth: Truth, path: &Path) -> TruthReport {
    let (_, t) = simulate_to_mcap(loaded, truth, path, WriterOptions::default(), "test")
        .expect("simulation records");
    t
}

/// A small calibrated campaign recorded to `path`: 40 and 70 rpm at
/// 6 N·m, `repeats` runs of `run_length_s` each at 200 Hz, seeded `seed`;
/// the config it ran.
pub fn two_condition_recording(
    seed: u64,
    repeats: u32,
    run_length_s: f64,
    path: &Path,
) -> LoadedConfig {
    let truth = Truth::realistic(seed, 200.0);
    let loaded = Plan {
        speeds: &[40.0, 70.0],
        torques: &[6.0],
        offsets: &[0.0],
        repeats,
        run_length_s,
        rate_hz: 200.0,
        ..SMALL
    }
    .calibrated(&truth);
    record(&loaded, truth, path);
    loaded
}

/// A bench measurement of a shaft the rig cannot spin with the chain off:
/// `law` at `speeds`, each of weight 1.
pub fn bench_points(law: &DragLaw, speeds: &[f64]) -> DragPoints {
    speeds
        .iter()
        .map(|&s| (s, law.torque_nm(rpm_to_rad_s(s)), 1.0))
        .collect()
}

/// Asserts that a fitted linear drag law's c0 and c1 lie within `max_z`
/// of their standard errors from the truth, printing each z.
pub fn assert_fit_recovers(fit: &BearingFit, truth: &DragLaw, max_z: f64, what: &str) {
    for (i, want) in [truth.c0_nm, truth.c1_nm_per_rad_s].into_iter().enumerate() {
        let se = fit.covariance[i][i].sqrt();
        let z = (fit.coefficients[i] - want) / se;
        eprintln!(
            "{what}, c{i}: {:.6e} ± {se:.1e} (truth {want:.6e}, z = {z:.2})",
            fit.coefficients[i]
        );
        assert!(
            z.abs() < max_z,
            "{what}: c{i} is {z:.2} standard errors from the truth"
        );
    }
}
