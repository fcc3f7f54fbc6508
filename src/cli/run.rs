//! Running one subcommand: progress bars and spinners while the library
//! works, then the summary it prints.

use super::args::*;
use indicatif::{ProgressBar, ProgressStyle};
use l3d_hdr::pipeline::{self, Progress};
use l3d_hdr::{DecomposeConfig, Stage};
use std::time::Duration;

pub(crate) fn run_sweep(a: &SweepArgs, quiet: bool) -> Result<(), l3d_hdr::Error> {
    if a.light_fields()? {
        return run_study(a, quiet);
    }
    if a.warm_start_cells {
        return Err(l3d_hdr::Error::param(
            "--warm-start-cells is for light fields (folders or patterns of views)",
        ));
    }
    // A layer-count sweep may start at one layer, where its --gap is idle.
    if a.param != CliSweepParam::Layers && a.param2 != Some(CliSweepParam::Layers) {
        a.display.check()?;
    }
    let mut cfg =
        l3d_hdr::sweep::SweepConfig::new(a.images.clone(), a.param.into(), a.values.clone(), {
            let mut job = DecomposeConfig::default();
            job.output_dir = a.output.clone();
            job.force = a.force;
            job.display = a.display.source();
            job.overrides = a.display.overrides();
            job.colour = a.shared.colour();
            job.peak = a.shared.peak();
            job.solver = a.shared.solver();
            job.downsample = a.shared.downsample;
            job
        });
    cfg.param2 = a.param2.map(Into::into);
    cfg.values2 = a.values2.clone();
    if let Some(t) = a.threshold_log10 {
        cfg.threshold_log10 = t;
    }
    cfg.quality_target = a
        .target_quality
        .as_deref()
        .map(l3d_hdr::frontier::QualityTarget::parse)
        .transpose()?;
    cfg.power_budget_w = a.power_budget;
    if let Some(c) = &a.chunk {
        cfg.chunk = l3d_hdr::sequence::frames::Chunk::parse(c)?;
    }
    let bar = super::counting_bar(quiet, "sweep [{bar:30}] {pos}/{len} cells");
    let report = l3d_hdr::sweep::run(&cfg, &mut super::count_on(&bar));
    bar.finish_and_clear();
    let r = report?;
    if !quiet {
        let grid = match cfg.param2 {
            Some(p2) => format!(" x {} = {:?}", p2.label(), cfg.values2),
            None => String::new(),
        };
        println!(
            "l3d-hdr design-sweep: {} image(s), {} = {:?}{grid}; solved {}, found finished {}",
            cfg.images.len(),
            cfg.param.label(),
            cfg.values,
            r.solved,
            r.skipped
        );
        if !r.missing.is_empty() {
            println!(
                "  waiting    {} cell(s) of other chunks; the last chunk to finish writes the tables",
                r.missing.len()
            );
            return Ok(());
        }
        for row in &r.rows {
            println!(
                "  {:>8}{} {:<12} PSNR(log10) {:6.2} dB  PU21-PSNR(peak 256) {:6.2} dB  PU21-PSNR(display peak) {:6.2} dB  J {:.4e}  {}",
                row.value,
                row.value2.map_or(String::new(), |v| format!(" x {v}")),
                format!("{:?}", row.mode).to_lowercase(),
                row.cone.psnr_log10_db,
                row.cone.pu21_psnr_db,
                row.cone.pu21_psnr_display_peak_db,
                row.objective,
                row.image
            );
        }
        let exact = r
            .rows
            .iter()
            .filter(|row| row.cone.psnr_log10_db > l3d_hdr::sweep::EXACT_DB)
            .count();
        if exact > 0 {
            println!(
                "  note       {exact} run(s) reproduce the target exactly (PSNR above {} dB): the plot draws them on its top edge, labelled \"{}\"",
                l3d_hdr::sweep::EXACT_DB,
                l3d_hdr::sweep::EXACT_LABEL
            );
        }
        let w = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.4}"));
        for d in &r.designs {
            println!(
                "  design   {:>8}{} {:>5} LEDs  needs {} W (mean {} W)  halo {} mm, overshoot {} log10  heuristic {:.4} W{}",
                d.value,
                d.value2.map_or(String::new(), |v| format!(" x {v}")),
                d.led_count,
                w(d.needed_power_max_w),
                w(d.needed_power_mean_w),
                w(d.halo_extent_max_mm),
                w(d.halo_overshoot_max_log10),
                d.heuristic_power_mean_w,
                if d.unreachable.is_empty() {
                    String::new()
                } else {
                    format!("  out of reach on {}", d.unreachable.join(", "))
                }
            );
        }
        if let Some(c) = &r.cheapest {
            println!("  {}", c.summary);
        }
        println!(
            "  wrote      {} to {}",
            r.outputs.join(", "),
            cfg.job.output_dir.display()
        );
    }
    Ok(())
}

/// `design-sweep` over light fields: layers x thickness.
fn run_study(a: &SweepArgs, quiet: bool) -> Result<(), l3d_hdr::Error> {
    if a.target_quality.is_some() {
        return Err(l3d_hdr::Error::param(
            "--target-quality and --power-budget are for images on LED displays, not light fields",
        ));
    }
    let cfg = a.study_config()?;
    let bar = super::counting_bar(quiet, "study [{bar:30}] {pos}/{len} cells");
    let report = l3d_hdr::lightfield::study::run(&cfg, &mut super::count_on(&bar));
    bar.finish_and_clear();
    let r = report?;
    if !quiet {
        println!(
            "l3d-hdr design-sweep: {} light field(s), layers {:?} x thickness {:?} mm; solved {}, found finished {}",
            cfg.inputs.len(),
            cfg.layers,
            cfg.thickness_mm,
            r.solved,
            r.skipped
        );
        for c in &r.cells {
            println!(
                "  {:>2} layers {:>7} mm  mean PSNR {:6.2} dB  RMS log error {:.4} Np  {} + {} iterations{}  {}",
                c.layers,
                c.thickness_mm,
                c.mean_psnr_db,
                c.rms_log_error_np,
                c.iterations,
                c.coarse_iterations,
                if c.converged { "" } else { " (not certified)" },
                c.input
            );
        }
        for b in &r.best_thickness {
            println!(
                "  best       {} layers: {} mm ({:.2} dB)  {}",
                b.layers, b.thickness_mm, b.mean_psnr_db, b.input
            );
        }
        if r.missing.is_empty() {
            println!(
                "  wrote      study.csv, study.json, study.svg, study.png, study.html to {}",
                cfg.output_dir.display()
            );
        } else {
            println!(
                "  waiting    {} cell(s) of other chunks; the last chunk to finish writes the tables",
                r.missing.len()
            );
        }
    }
    Ok(())
}

/// `--exposure`: how the global scale is chosen when no `--peak-*` option
/// is given.
pub(crate) fn stage_spinner(quiet: bool) -> ProgressBar {
    if quiet {
        ProgressBar::hidden()
    } else {
        let b = super::shown(ProgressBar::new_spinner());
        b.enable_steady_tick(Duration::from_millis(120));
        b
    }
}

pub(crate) fn run_compare(args: &CompareArgs, quiet: bool) -> Result<(), l3d_hdr::Error> {
    args.job.display.check()?;
    let mut cfg = l3d_hdr::compare::CompareConfig::default();
    cfg.job = args.job.config();
    cfg.halo_radius_mm = args.halo_radius_mm;
    cfg.error_map_max_log10 = args.error_max_log10;
    cfg.frontier_points = args.frontier_points;
    if let Some(t) = args.threshold_log10 {
        cfg.threshold_log10 = t;
    }
    let bar = stage_spinner(quiet);
    let report = l3d_hdr::compare::run(&cfg, &mut |p| {
        if let Progress::Stage(s) = p {
            bar.set_message(s.to_string());
        }
    });
    bar.finish_and_clear();
    let r = report?;
    // The optimum that stopped short of its stop rule says so on stderr,
    // as decompose does (the heuristic has no stop rule).
    for m in r
        .modes
        .iter()
        .filter(|m| m.mode == l3d_hdr::Mode::Tomographic)
    {
        if !quiet && !m.converged {
            eprintln!(
                "l3d-hdr: warning: the tomographic solve stopped at {} iterations before its stop rule (optimality {:.2e}): the optimum is not certified (--require-convergence makes this exit 5)",
                m.iterations,
                m.optimality
            );
        }
    }
    if !quiet {
        println!("l3d-hdr compare: {}", cfg.job.input.display());
        println!(
            "  display    {} ({}x{} solved)",
            r.display.name, r.width, r.height
        );
        for m in &r.modes {
            println!(
                "  {:<12} J {:.4e}  PSNR(log10) {:.2} dB  PU21-PSNR(peak 256) {:.2} dB  PU21-PSNR(display peak) {:.2} dB  over thr {:.2} %  halo {}  {}time {:.2} s",
                format!("{:?}", m.mode).to_lowercase(),
                m.objective,
                m.cone.psnr_log10_db,
                m.cone.pu21_psnr_db,
                m.cone.pu21_psnr_display_peak_db,
                100.0 * m.cone.fraction_over_threshold,
                m.halo
                    .as_ref()
                    .map_or("-".to_string(), |h| format!("{:.1} mm", h.extent_mm)),
                m.power_w.map_or(String::new(), |p| format!("power {p:.2} W  ")),
                m.time_s
            );
            print_error_sources(&m.error_sources);
        }
        if let Some(f) = &r.frontier {
            let q = &f.equal_quality;
            println!(
                "  frontier   {} points, {} iterations, {:.2} s; the heuristic's J {}",
                f.points.len(),
                f.iterations,
                f.solve_time_s,
                match (q.power_w, q.saving_fraction) {
                    (Some(p), Some(s)) => format!(
                        "at {p:.4} W ({:.1} % less power than its {:.4} W)",
                        100.0 * s,
                        f.heuristic_power_w
                    ),
                    _ => format!("not crossed ({})", q.status),
                }
            );
        }
        println!(
            "  wrote      {} to {}",
            r.outputs.join(", "),
            cfg.job.output_dir.display()
        );
    }
    Ok(())
}

pub(crate) fn run_decompose(args: &DecomposeArgs, quiet: bool) -> Result<(), l3d_hdr::Error> {
    args.job.display.check()?;
    let cfg = args.config();
    let bar = if quiet {
        ProgressBar::hidden()
    } else {
        let b = super::shown(ProgressBar::new_spinner());
        b.enable_steady_tick(Duration::from_millis(120));
        b
    };
    // The solve's bar measures progress towards the certificate: the
    // log of the gap over the gap that stops it, from the first iteration's.
    let solve_style = ProgressStyle::with_template("{spinner} solve   [{bar:30}] {msg}")
        .expect("template")
        .progress_chars("=> ");
    let write_style =
        ProgressStyle::with_template("{spinner} write   [{bar:30}] {pos}/{len} files")
            .expect("template")
            .progress_chars("=> ");
    let tile_style = ProgressStyle::with_template(
        "{spinner} solve   [{bar:30}] tile {pos}/{len}  {elapsed} (eta {eta})",
    )
    .expect("template")
    .progress_chars("=> ");
    let mut mode = None;
    let mut certificate = CertificateProgress::default();
    let outcome = pipeline::decompose(&cfg, &mut |p| match p {
        Progress::Stage(s) => {
            if s != Stage::Solve && s != Stage::Write {
                bar.set_style(ProgressStyle::default_spinner());
                bar.set_message(s.to_string());
            }
            mode = Some(s);
        }
        Progress::Solver(st) => {
            if mode == Some(Stage::Solve) && st.iteration == 1 {
                bar.set_style(solve_style.clone());
                bar.set_length(CertificateProgress::STEPS);
                certificate = CertificateProgress::default();
            }
            certificate.show(&bar, &st);
        }
        Progress::Writing { done, total } => {
            if done <= 1 {
                bar.set_style(write_style.clone());
                bar.set_length(total as u64);
            }
            bar.set_position(done as u64);
        }
        Progress::Tiles { done, total } => {
            if done == 0 {
                bar.set_style(tile_style.clone());
                bar.set_length(total as u64);
            }
            bar.set_position(done as u64);
        }
    });
    bar.finish_and_clear();
    let outcome = outcome?;
    if !quiet {
        if let Some(w) = not_converged_warning(&outcome.report) {
            eprintln!("l3d-hdr: warning: {w}");
        }
    }
    if !quiet {
        let r = &outcome.report;
        println!("l3d-hdr decompose: {}", r.input.path.display());
        println!(
            "  display    {} ({} layers, {}x{} views over {} deg, range {:.0}:1)",
            r.display.name,
            r.display.layer.len(),
            r.display.views.n,
            r.display.views.n,
            r.display.views.fov_deg,
            r.target.dynamic_range
        );
        println!(
            "  image      {}x{} solved at {}x{}, clipped {:.3}% black / {:.3}% peak",
            r.input.width,
            r.input.height,
            r.input.solved_width,
            r.input.solved_height,
            100.0 * r.target.clipped_low_fraction,
            100.0 * r.target.clipped_high_fraction
        );
        println!(
            "  colour     {} -> {}{}",
            r.colour.input_colourspace,
            r.colour.working_colourspace,
            if r.colour.working_chromaticities.is_some() {
                " (EXR outputs tagged with its chromaticities)"
            } else {
                " (no chromaticities known: EXR outputs untagged)"
            }
        );
        println!(
            "  exposure   {}: scale {:.4e}, clipping error {:.3e} nepers^2 per pixel, {:.3}% of pixels zero",
            r.target.peak_rule.label(),
            r.target.scale,
            r.target.clipping_error_np2,
            100.0 * r.target.zero_fraction
        );
        println!(
            "  solver     {} iterations{}, objective {:.6e}, optimality {:.2e} ({})",
            r.solver.iterations,
            match r.solver.single_precision_iterations {
                Some(n) if n > 0 => format!(" ({n} with f32 products, then f64)"),
                _ => String::new(),
            },
            r.objective,
            r.optimality,
            if r.config.mode == l3d_hdr::Mode::Heuristic {
                "heuristic, not an optimum"
            } else if r.solver.converged {
                "converged"
            } else {
                "NOT converged"
            }
        );
        let mut start = r.solver.coarse.as_ref();
        let mut label = "start      coarse solve";
        while let Some(c) = start {
            println!(
                "  {label} at {}x{}: {} iterations, {:.2} s",
                c.width, c.height, c.iterations, c.time_s
            );
            start = c.start.as_deref();
            label = "           its start";
        }
        if let (Some(rel), Some(rms)) = (r.solver.relative_gap, r.solver.rms_excess_np) {
            println!(
                "  certified  objective within {:.2e} of the optimum, views within {:.1e} nepers RMS of the optimum's (duality gap {:.2e}{})",
                rel,
                rms,
                r.solver.gap.unwrap_or(f64::NAN),
                match r.solver.stop_rule {
                    Some(rule) => format!("; stopped by the {} rule", rule.name()),
                    None => String::new(),
                }
            );
        }
        if let Some(m) = &r.metrics {
            println!(
                "  error      RMS {:.4} nepers, PSNR(log10 Y) {:.2} dB over the cone, max {:.3} log10",
                m.rms_log_error, m.psnr_log10_db, m.max_abs_error_log10
            );
            print_error_sources(&m.error_sources);
        }
        if let Some(t) = &r.solver.tiles {
            println!(
                "  tiles      {} tiles of {} px (+{} px halo), slowest {} iterations, {} iterations in all, {}",
                t.count,
                t.plan.core_px,
                t.plan.halo_px,
                t.max_tile_iterations,
                t.total_iterations,
                if t.all_tiles_converged {
                    "every tile converged"
                } else {
                    "NOT every tile converged"
                }
            );
        }
        if let Some(b) = &r.backlight {
            println!(
                "  backlight  {} LEDs, {:.2} W of {:.1} W{}, levels {:.4}..{:.4}{}",
                b.leds,
                b.power_w,
                b.full_power_w,
                b.power_cap_w
                    .map_or(String::new(), |c| format!(" (cap {c} W)")),
                b.level_min,
                b.level_max,
                r.solver
                    .led_optimality
                    .map_or(String::new(), |o| format!(", LED optimality {o:.2e}"))
            );
        }
        println!(
            "  wrote      {} files to {}",
            r.outputs.len(),
            outcome.output_dir.display()
        );
        println!(
            "  time       {:.2} s (solve {:.2} s)",
            r.total_time_s,
            r.timings_s.get("solve").copied().unwrap_or(0.0)
        );
    }
    Ok(())
}

/// Where the error comes from: the target's clipped pixels and its
/// isolated outliers, with their share of `J` and their largest error.
fn print_error_sources(s: &l3d_hdr::ErrorSources) {
    let class = |c: &l3d_hdr::PixelClass| {
        format!(
            "{:.2}% of pixels, {:.1}% of J, max {:.3} log10",
            100.0 * c.pixel_fraction,
            100.0 * c.j_share,
            c.max_abs_error_log10
        )
    };
    println!(
        "  sources    target at black: {}; at peak: {}; elsewhere max {:.3} log10",
        class(&s.at_black),
        class(&s.at_peak),
        s.elsewhere_max_abs_error_log10
    );
    let o = &s.outliers;
    println!(
        "  outliers   {} isolated pixels (> {}x from their 3x3 median): {:.1}% of J, max {:.3} log10{}",
        o.class.pixels,
        o.factor,
        100.0 * o.class.j_share,
        o.class.max_abs_error_log10,
        if o.first_xy.is_empty() {
            String::new()
        } else {
            format!(
                ", first at {}",
                o.first_xy
                    .iter()
                    .take(5)
                    .map(|[x, y]| format!("({x},{y})"))
                    .collect::<Vec<_>>()
                    .join(" ")
            )
        }
    );
}

/// For a tomographic solve that stopped short of its stop rule: what it
/// reached against what was asked, on one line.
fn not_converged_warning(r: &l3d_hdr::report::Report) -> Option<String> {
    let s = &r.solver;
    if r.config.mode == l3d_hdr::Mode::Heuristic || s.converged {
        return None;
    }
    let mut reached = Vec::new();
    let mut asked = Vec::new();
    if let (Some(rel), true) = (s.relative_gap, s.gap_tolerance > 0.0) {
        reached.push(format!("objective within {rel:.2e} of the optimum"));
        asked.push(format!("within {:.1e}", s.gap_tolerance));
        if let (Some(rms), true) = (s.rms_excess_np, s.rms_tolerance_np > 0.0) {
            reached.push(format!(
                "views within {rms:.1e} nepers RMS of the optimum's"
            ));
            asked.push(format!("within {:.1e} nepers", s.rms_tolerance_np));
        }
    }
    if let Some(t) = s.tolerance {
        reached.push(format!("optimality {:.2e}", s.optimality));
        asked.push(format!("optimality {t:.1e}"));
        if let Some(o) = s.led_optimality {
            reached.push(format!("LED optimality {o:.2e}"));
            asked.push(format!("LED optimality {t:.1e}"));
        }
    }
    if reached.is_empty() {
        reached.push(format!("optimality {:.2e}", s.optimality));
        asked.push("its stop rule".into());
    }
    Some(format!(
        "the solver stopped at {} iterations (limit {}) before its stop rule: reached {}, asked for {}; the result is not certified (--require-convergence makes this exit 5)",
        s.iterations,
        r.config.solver.max_iterations,
        reached.join(", "),
        asked.join(", ")
    ))
}

pub(crate) fn run_mtf(a: &MtfArgs, quiet: bool) -> Result<(), l3d_hdr::Error> {
    a.display.check()?;
    use l3d_hdr::Mode;
    let sweep_gap_mm = match &a.sweep {
        None => Vec::new(),
        Some(s) => {
            let (name, values) = s.split_once('=').ok_or_else(|| {
                l3d_hdr::Error::param(format!("--sweep must look like gap=0,1,2 (got '{s}')"))
            })?;
            if name.trim() != "gap" {
                return Err(l3d_hdr::Error::param(format!(
                    "--sweep supports 'gap' (mm), got '{name}'"
                )));
            }
            values
                .split(',')
                .map(|v| {
                    v.trim().parse::<f64>().map_err(|_| {
                        l3d_hdr::Error::param(format!("--sweep gap value '{v}' is not a number"))
                    })
                })
                .collect::<Result<Vec<f64>, _>>()?
        }
    };
    let mut cfg = l3d_hdr::mtf::MtfConfig::default();
    cfg.display = a.display.source();
    cfg.overrides = a.display.overrides();
    cfg.modes = match a.mode {
        MtfMode::Tomographic => vec![Mode::Tomographic],
        MtfMode::Heuristic => vec![Mode::Heuristic],
        MtfMode::Both => vec![Mode::Tomographic, Mode::Heuristic],
    };
    cfg.modulations = a.modulation.clone();
    cfg.viewing_distance_mm = a.viewing_distance_mm;
    cfg.sweep_gap_mm = sweep_gap_mm;
    cfg.output_dir = a.output.clone();
    cfg.force = a.force;
    let bar = super::counting_bar(quiet, "{spinner} mtf     [{bar:30}] curve {pos}/{len}");
    let report = l3d_hdr::mtf::run(&cfg, &mut super::count_on(&bar));
    bar.finish_and_clear();
    let report = report?;
    if !quiet {
        println!(
            "l3d-hdr mtf: {} ({} curves)",
            report.display.name,
            report.curves.len()
        );
        for c in report
            .curves
            .iter()
            .filter(|c| c.orientation == l3d_hdr::mtf::Orientation::Horizontal)
        {
            println!(
                "  {:40} MTF50 {:>9}  finest grille {}",
                c.label,
                c.mtf50.label(2, "/mm", "<", ">"),
                c.finest_grille_contrast
                    .map(|v| format!("{v:.3}"))
                    .unwrap_or_else(|| "-".into())
            );
        }
        println!(
            "  wrote      {} files to {}",
            report.outputs.len(),
            a.output.display()
        );
    }
    Ok(())
}

pub(crate) fn run_dof(a: &DofArgs, quiet: bool) -> Result<(), l3d_hdr::Error> {
    let cfg = a.config()?;
    let report = l3d_hdr::dof::run(&cfg)?;
    if !quiet {
        println!(
            "l3d-hdr dof: {} ({} layers, {} mm, f0 {:.3} cycles/mm)",
            report.display.name,
            report.display.layer.len(),
            report.thickness_mm,
            report.f0_cycles_per_mm
        );
        let depths: Vec<String> = report
            .table
            .iter()
            .map(|r| format!("{:>8.2}", r.depth_mm))
            .collect();
        println!("  {:56} {}  (d_o, mm)", "cycles/mm at", depths.join(" "));
        for (i, c) in report.curves.iter().enumerate() {
            let v: Vec<String> = report
                .table
                .iter()
                .map(|r| format!("{:>8.3}", r.cycles_per_mm[i]))
                .collect();
            println!("  {:56} {}", c.label, v.join(" "));
        }
        for e in &report.gaussian_excess {
            println!(
                "  Eq. 17 over the exact bound, {} layers: at most {:.1} % (at {:.2} mm), {:.1} % on average",
                e.layers,
                100.0 * e.max_relative,
                e.at_depth_mm,
                100.0 * e.mean_relative
            );
        }
        println!(
            "  wrote      {} files to {}",
            report.outputs.len(),
            a.output.display()
        );
    }
    Ok(())
}

/// A progress bar over a sequence's frames.
fn frame_bar(quiet: bool, label: &str) -> ProgressBar {
    if quiet {
        ProgressBar::hidden()
    } else {
        super::shown(ProgressBar::new(0)).with_style(
            ProgressStyle::with_template(&format!(
                "{{spinner}} {label} [{{bar:30}}] frame {{pos}}/{{len}}  {{msg}}  {{elapsed}} (eta {{eta}})"
            ))
            .expect("template")
            .progress_chars("=> "),
        )
    }
}

fn on_frame(bar: &ProgressBar, p: &l3d_hdr::sequence::SequenceProgress) {
    use l3d_hdr::sequence::SequenceProgress;
    match p {
        SequenceProgress::Frame {
            done,
            total,
            number,
            skipped,
        } => {
            bar.set_length(*total as u64);
            bar.set_position(*done as u64);
            bar.set_message(if *skipped {
                format!("{number} finished, skipped")
            } else {
                format!("{number}")
            });
        }
        SequenceProgress::Job(Progress::Solver(s)) if s.iteration % 16 == 1 => {
            bar.tick();
        }
        SequenceProgress::Job(_) => {}
    }
}

pub(crate) fn print_sequence_summary(
    r: &l3d_hdr::sequence::merge::SequenceReport,
    dir: &std::path::Path,
) {
    let s = &r.summary;
    let flicker = match (s.flicker_rms_mean_np, s.flicker_rms_max_np) {
        (Some(mean), Some(max)) => format!("flicker RMS mean {mean:.2e} max {max:.2e} nepers"),
        _ => "no frame's flicker measured".into(),
    };
    println!(
        "  {:<12} {} of {} frames finished, {} iterations, mean J {:.4e}, {flicker}",
        format!("{:?}", r.mode).to_lowercase(),
        s.finished,
        s.frames,
        s.iterations,
        s.objective_mean_np2,
    );
    if let Some(x) = &s.iterations_saved {
        println!(
            "  warm starts saved {} of {} cold-start iterations ({:.1} %) over {} frames",
            x.saved,
            x.cold_iterations,
            100.0 * x.saved_fraction,
            x.frames
        );
    }
    if let Some(a) = s.flicker_along_motion_rms_mean_np {
        println!("  along      the motion, flicker RMS mean {a:.2e} nepers");
    }
    if let Some(e) = &s.temporal_effect {
        println!(
            "  temporal   W = {} {} the flicker {} ({:.2e} against {:.2e} nepers without it; lower on {} of {} frames) for J {:+.1} %",
            r.temporal_weight,
            if e.flicker_rms_mean_np < e.flicker_rms_mean_without_np {
                "lowered"
            } else {
                "RAISED"
            },
            e.flicker_measure,
            e.flicker_rms_mean_np,
            e.flicker_rms_mean_without_np,
            e.lowered_on,
            e.frames,
            100.0 * (e.objective_mean_np2 / e.objective_mean_without_np2 - 1.0)
        );
        if e.flicker_rms_mean_np >= e.flicker_rms_mean_without_np {
            eprintln!(
                "l3d-hdr: warning: --temporal-weight {} raised the flicker on this clip; a smaller weight, or none, flickers less",
                r.temporal_weight
            );
        }
    }
    if !r.missing.is_empty() {
        println!("  missing    {} frames: {:?}", r.missing.len(), r.missing);
    }
    if !s.unplanned_cold_starts.is_empty() {
        println!(
            "  cold       frames {:?} started cold: their previous frame was not finished",
            s.unplanned_cold_starts
        );
    }
    println!(
        "  wrote      sequence.json, sequence.html to {}",
        dir.display()
    );
}

pub(crate) fn run_sequence(a: &SequenceArgs, quiet: bool) -> Result<(), l3d_hdr::Error> {
    a.decompose.job.display.check()?;
    let cfg = a.config()?;
    let bar = frame_bar(quiet, "sequence");
    let out = l3d_hdr::sequence::run(&cfg, &mut |p| on_frame(&bar, &p));
    bar.finish_and_clear();
    let c = out?;
    if !quiet && !c.unconverged.is_empty() {
        eprintln!(
            "l3d-hdr: warning: {} frames stopped at --max-iterations without meeting the stop rule (frames {:?}); their reports give the bound reached",
            c.unconverged.len(),
            c.unconverged
        );
    }
    if !quiet {
        println!(
            "l3d-hdr decompose-sequence: {} (chunk {}: {} frames, {} solved, {} finished before and skipped) in {:.1} s",
            cfg.input.display(),
            c.chunk,
            c.frames.len(),
            c.solved.len(),
            c.skipped.len(),
            c.time_s
        );
        if !c.cold_starts.is_empty() {
            println!(
                "  cold       frames {:?} started cold: their previous frame was not finished",
                c.cold_starts
            );
        }
        if c.chunk.count == 1 {
            let r = l3d_hdr::sequence::merge::merge(&cfg.output_dir)?;
            print_sequence_summary(&r, &cfg.output_dir);
        } else {
            println!(
                "  wrote      chunks/chunk-{}-of-{}.json to {}; merge with l3d-hdr sequence-report",
                c.chunk.index,
                c.chunk.count,
                cfg.output_dir.display()
            );
        }
    }
    Ok(())
}

pub(crate) fn run_stream(a: &StreamArgs, quiet: bool) -> Result<(), l3d_hdr::Error> {
    use std::fs::File;
    use std::io::{BufReader, Write};
    a.display.check()?;
    let cfg = a.config()?;
    // Nothing is opened or created before the run is known to be possible.
    l3d_hdr::stream::check(&cfg)?;
    let display = cfg.job.display.resolve(&cfg.job.overrides)?;
    let input: Box<dyn std::io::Read> = match &cfg.input {
        Some(p) => Box::new(BufReader::with_capacity(
            1 << 20,
            File::open(p).map_err(|e| l3d_hdr::Error::io(p, e))?,
        )),
        None => Box::new(std::io::stdin().lock()),
    };
    // Files and named pipes alike: opened for writing (a pipe's reader
    // must be there), truncated if they are files.
    let create = |p: &std::path::Path| -> Result<Box<dyn Write>, l3d_hdr::Error> {
        Ok(Box::new(
            File::create(p).map_err(|e| l3d_hdr::Error::io(p, e))?,
        ))
    };
    let layers = (0..display.layers.len())
        .map(|k| create(&cfg.layer_path(k)))
        .collect::<Result<Vec<_>, _>>()?;
    let leds = match (&cfg.led_out, &display.led) {
        (Some(p), Some(_)) => Some(create(p)?),
        (Some(_), None) => {
            return Err(l3d_hdr::Error::param(format!(
                "--led-out is for LED displays; {} has a uniform backlight",
                display.name
            )))
        }
        _ => None,
    };
    let report = cfg.report.as_deref().map(create).transpose()?;
    let bar = super::counting_bar(quiet, "{spinner} stream  {pos} frames {msg}");
    let io = l3d_hdr::stream::StreamIo {
        input,
        layers,
        leds,
        report,
    };
    let out = l3d_hdr::stream::run(&cfg, io, &mut |r| {
        bar.set_position(r.frame as u64 + 1);
        bar.set_message(format!(
            "({:.1} ms, {} iterations)",
            1e3 * r.times.total_s,
            r.iterations
        ));
    });
    bar.finish_and_clear();
    let s = out?;
    if !quiet {
        let m = &s.mean;
        eprintln!(
            "l3d-hdr decompose-stream: {} frames of {}x{} in {:.2} s, {:.2} frames/s, reference peak {:.6} (input units at the display peak); per frame {:.1} ms: read {:.1}, colour {:.1}, solve {:.1} ({:.1} iterations), drive {:.1}, write {:.1}, metrics {:.1}{}",
            s.frames,
            cfg.width,
            cfg.height,
            s.time_s,
            s.frames_per_s,
            s.reference_peak,
            1e3 * m.total_s,
            1e3 * m.read_s,
            1e3 * m.colour_s,
            1e3 * m.solve_s,
            s.mean_iterations,
            1e3 * m.drive_s,
            1e3 * m.write_s,
            1e3 * m.metrics_s,
            if s.unconverged > 0 {
                format!("; {} frames met no stop rule (see the report's gap)", s.unconverged)
            } else {
                String::new()
            }
        );
    }
    Ok(())
}

pub(crate) fn run_compare_sequence(
    args: &CompareSequenceArgs,
    quiet: bool,
) -> Result<(), l3d_hdr::Error> {
    use l3d_hdr::sequence::compare::{CompareSequenceConfig, CompareSequenceProgress};
    let a = &args.sequence;
    a.decompose.job.display.check()?;
    let cfg = a.config()?;
    let bar = frame_bar(quiet, "compare");
    let config = CompareSequenceConfig {
        sequence: cfg.clone(),
        equal_quality: args.equal_quality,
    };
    let out = l3d_hdr::sequence::compare::run(&config, &mut |p| match p {
        CompareSequenceProgress::Sequence(_, p) => on_frame(&bar, &p),
        CompareSequenceProgress::EqualQuality { done, total } => {
            bar.set_length(total as u64);
            bar.set_position(done as u64);
            bar.set_message("equal quality");
        }
    });
    bar.finish_and_clear();
    let r = out?;
    if !quiet {
        println!("l3d-hdr compare-sequence: {}", cfg.input.display());
        print_sequence_summary(&r.tomographic, &cfg.output_dir.join("tomographic"));
        print_sequence_summary(&r.heuristic, &cfg.output_dir.join("heuristic"));
        if let Some(e) = &r.equal_quality {
            println!(
                "  equal quality: {:.4} Ws against the heuristic's {:.4} Ws, saving {:.1} % ({} of {} frames matched, {:.2} s)",
                e.equal_quality_energy_ws,
                e.heuristic_energy_ws,
                100.0 * e.saving_fraction,
                e.matched,
                e.frames.len(),
                e.time_s
            );
        }
        println!(
            "  wrote      compare-sequence.html, compare-sequence.json to {}",
            cfg.output_dir.display()
        );
    }
    Ok(())
}

/// Progress of a solve towards its stop, for a bar of [`Self::STEPS`]:
/// with a gap rule, `ln(gap_1 / gap) / ln(gap_1 / stop_gap)` from the
/// first iteration's gap `gap_1` (the gap falls roughly geometrically, so
/// the log is what moves evenly); else the iteration count over the limit.
/// The bar never moves back: the gap rises for a few iterations at a time.
#[derive(Debug, Default)]
pub(crate) struct CertificateProgress {
    first_gap: Option<f64>,
    best: u64,
}

impl CertificateProgress {
    pub(crate) const STEPS: u64 = 1000;

    /// Move `bar` to iteration `st` and, every 16 iterations, say where
    /// the gap stands against its stop (else the iteration count and the
    /// optimality measure).
    pub(crate) fn show(&mut self, bar: &ProgressBar, st: &l3d_hdr::IterationState) {
        let position = self.update(st);
        if st.iteration % 16 == 1 {
            bar.set_position(position);
            bar.set_message(match (st.gap, st.stop_gap) {
                (Some(g), Some(stop)) => format!(
                    "iter {}  gap {:.1e}, stops at {:.1e}",
                    st.iteration, g, stop
                ),
                _ => format!(
                    "iter {}/{}  optimality {:.2e}",
                    st.iteration, st.max_iterations, st.optimality
                ),
            });
        }
    }

    /// The bar's position after iteration `st`.
    pub(crate) fn update(&mut self, st: &l3d_hdr::IterationState) -> u64 {
        let fraction = match (st.gap, st.stop_gap) {
            (Some(gap), Some(stop)) if stop > 0.0 && gap.is_finite() => {
                let first = *self.first_gap.get_or_insert(gap.max(stop));
                if gap <= stop {
                    1.0
                } else if first <= stop {
                    0.0
                } else {
                    (first / gap).ln() / (first / stop).ln()
                }
            }
            _ => st.iteration as f64 / st.max_iterations.max(1) as f64,
        };
        let position = (fraction.clamp(0.0, 1.0) * Self::STEPS as f64).round() as u64;
        self.best = self.best.max(position);
        self.best
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use l3d_hdr::IterationState;

    fn state(iteration: usize, gap: f64, stop_gap: Option<f64>) -> IterationState {
        IterationState {
            iteration,
            max_iterations: 20000,
            objective: 1.0,
            optimality: 1.0,
            gap: Some(gap),
            stop_gap,
        }
    }

    /// The bar moves by the log of the gap between the first iteration's
    /// and the stop's, reaches the end at the stop, and never moves back;
    /// without a gap rule it counts iterations against the limit.
    #[test]
    fn the_solve_bar_measures_the_gap_against_its_stop() {
        let mut p = CertificateProgress::default();
        assert_eq!(p.update(&state(1, 1e-2, Some(1e-6))), 0);
        assert_eq!(p.update(&state(2, 1e-4, Some(1e-6))), 500);
        assert_eq!(p.update(&state(3, 1e-3, Some(1e-6))), 500, "never back");
        assert_eq!(p.update(&state(4, 1e-5, Some(1e-6))), 750);
        assert_eq!(p.update(&state(5, 9e-7, Some(1e-6))), 1000);
        let mut p = CertificateProgress::default();
        assert_eq!(p.update(&state(5000, 1e-2, None)), 250);
    }
}
