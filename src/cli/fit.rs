//! `chainrig fit`: least-squares μ and D_chain, pooled over campaigns.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};

use chainrig::core::campaign::CampaignReport;
use chainrig::model::ZhangTak;
use chainrig::model::compare::{CompareOptions, ErrorRange, compare};
use chainrig::model::fit::{FitResult, Weighting, fit_reports};
use chainrig::report::fmt_sig;

use super::campaigns::Campaigns;

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    campaigns: Campaigns,
    /// Write the fit as JSON here.
    #[arg(long)]
    out: Option<PathBuf>,
}

pub fn run(args: Args) -> Result<()> {
    let opts = args.campaigns.fit_options()?;
    let loaded = args.campaigns.load()?;
    let base = args.campaigns.model_of(&loaded[0])?;
    for c in &loaded[1..] {
        if args.campaigns.model_of(c)? != base {
            bail!(
                "{}: its chain geometry or model reading differs from {}'s; a pooled fit needs one chain, fit them one at a time",
                c.source,
                loaded[0].source
            );
        }
    }
    let reports: Vec<_> = loaded.iter().map(|c| &c.results).collect();
    let fit = fit_reports(&base, &reports, &opts)?;
    print_fit(&fit, &base, &reports, args.campaigns.offset_deg);
    if let Some(p) = &args.out {
        std::fs::write(p, fit.to_json()).with_context(|| format!("writing {}", p.display()))?;
        eprintln!("wrote {}", p.display());
    }
    Ok(())
}

fn print_fit(
    fit: &FitResult,
    base: &ZhangTak,
    reports: &[&CampaignReport],
    offset_deg: Option<f64>,
) {
    println!(
        "fit of {} (preset {}) to {} conditions{}, weighting: {}",
        fit.model,
        fit.preset,
        fit.points,
        if fit.skipped.is_empty() {
            String::new()
        } else {
            format!(" ({} skipped)", fit.skipped.len())
        },
        match fit.weighting {
            Weighting::CombinedUncertainty => "1/u_combined²",
            Weighting::Unweighted => "none (some condition has no uncertainty)",
        }
    );
    println!(
        "{:<18} {:>12} {:>12} {:>14}",
        "parameter", "initial", "fitted", "standard error"
    );
    for p in &fit.parameters {
        let name = if p.unit.is_empty() {
            p.name.to_string()
        } else {
            format!("{} [{}]", p.name, p.unit)
        };
        println!(
            "{:<18} {:>12} {:>12} {:>14}{}",
            name,
            fmt_sig(p.initial),
            fmt_sig(p.value),
            fmt_sig(p.standard_error),
            if p.at_bound { "  (at bound 0)" } else { "" }
        );
    }
    for i in 0..fit.parameters.len() {
        for j in i + 1..fit.parameters.len() {
            println!(
                "correlation {}–{}: {:.3}",
                fit.parameters[i].name, fit.parameters[j].name, fit.correlation[i][j]
            );
        }
    }
    println!(
        "χ²/dof {:.3} ({} dof), residual RMS {:.4} → {:.4} points, {} iterations{}",
        fit.chi2_per_dof,
        fit.degrees_of_freedom,
        fit.residual_rms_points_before,
        fit.residual_rms_points_after,
        fit.iterations,
        if fit.converged {
            ""
        } else {
            " (NOT converged)"
        }
    );
    let range = |r: &Option<ErrorRange>| r.as_ref().map_or("–".into(), |r| r.describe(3, true));
    println!("error range before: {}", range(&fit.error_range_before));
    println!("error range after:  {}", range(&fit.error_range_after));
    let fitted = ZhangTak {
        geometry: fit.geometry.clone(),
        options: base.options,
    };
    for r in reports {
        let opts = |m: &ZhangTak| CompareOptions {
            damping_ns_per_m: m.geometry.damping_ns_per_m,
            assume_offset_deg: offset_deg,
        };
        let before = compare(r, base, &opts(base));
        let after = compare(r, &fitted, &opts(&fitted));
        for s in &before.sweeps {
            let a = after.sweeps.iter().find(|t| {
                t.kind == s.kind
                    && t.offset_deg == s.offset_deg
                    && t.fixed_speed_rpm == s.fixed_speed_rpm
                    && t.fixed_torque_nm == s.fixed_torque_nm
            });
            println!(
                "  {} {} sweep, {}: {:.3}–{:.3} → {} points",
                r.recording.as_deref().unwrap_or("campaign"),
                s.kind.as_str(),
                s.label(),
                s.range.abs_delta_points_min,
                s.range.abs_delta_points_max,
                a.map_or("–".into(), |a| format!(
                    "{:.3}–{:.3}",
                    a.range.abs_delta_points_min, a.range.abs_delta_points_max
                ))
            );
        }
    }
    for s in &fit.skipped {
        println!("skipped: {s}");
    }
}
