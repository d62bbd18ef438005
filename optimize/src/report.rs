//! Output files: `evaluations.csv`, `result.json` and the SVG plots.

use std::io::Write;
use std::path::{Path, PathBuf};

use plotters::prelude::*;

use crate::search::{EvalStatus, Evaluation, Phase, SearchResult, SweepResult};

/// Errors writing the report.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// A file could not be written.
    #[error("cannot write {path}: {source}; choose another --report directory")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The plot could not be drawn.
    #[error("cannot draw {path}: {message}")]
    Plot {
        /// The file.
        path: PathBuf,
        /// plotters' error.
        message: String,
    },
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> ReportError + '_ {
    move |source| ReportError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn opt(v: Option<f64>) -> String {
    v.map_or(String::new(), |v| format!("{v}"))
}

/// Write every evaluation as CSV (one row each, in completion order).
pub fn write_evaluations_csv(path: &Path, evals: &[Evaluation]) -> Result<(), ReportError> {
    let mut s = String::from(
        "phase,amplitude,frequency,log10_frequency,migration_time,t_steady,ratio,status,path_length,v_star,peak_d12,t_max,wall_s,cached,params,reason\n",
    );
    for e in evals {
        let params = e
            .params
            .iter()
            .map(|(k, v)| format!("{k}={v}"))
            .collect::<Vec<_>>()
            .join(" ");
        let reason = e
            .reason
            .as_deref()
            .unwrap_or("")
            .replace('"', "'")
            .replace('\n', " | ");
        s.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{:.3},{},\"{}\",\"{}\"\n",
            e.phase.as_str(),
            e.amplitude,
            e.frequency,
            e.frequency.log10(),
            opt(e.migration_time),
            opt(e.t_steady),
            e.ratio,
            e.status.as_str(),
            opt(e.path_length),
            opt(e.v_star),
            opt(e.peak_d12),
            e.t_max,
            e.wall_s,
            e.cached,
            params,
            reason
        ));
    }
    std::fs::write(path, s).map_err(io(path))
}

/// Write a JSON value, pretty-printed.
pub fn write_json(path: &Path, value: &serde_json::Value) -> Result<(), ReportError> {
    let mut f = std::fs::File::create(path).map_err(io(path))?;
    let text = serde_json::to_string_pretty(value).expect("JSON values serialize");
    f.write_all(text.as_bytes()).map_err(io(path))?;
    f.write_all(b"\n").map_err(io(path))
}

fn plot_err(path: &Path) -> impl Fn(String) -> ReportError + '_ {
    move |message| ReportError::Plot {
        path: path.to_path_buf(),
        message,
    }
}

/// y range covering the finite, non-penalized values, with a margin; penalized points are
/// drawn at the top edge.
fn y_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.1).max(0.02 * hi.abs().max(1e-3));
    ((lo - pad).max(0.0), hi + pad)
}

/// `ratio_vs_frequency.svg`: T*/T*_steady against f* (log axis): the scan (blue line and
/// dots), the refinement (red crosses), penalized runs (grey triangles at the top edge)
/// and the optimum (green ring and dashed vertical line, labelled).
pub fn plot_search(
    path: &Path,
    result: &SearchResult,
    evals: &[Evaluation],
) -> Result<(), ReportError> {
    let err = plot_err(path);
    let pts: Vec<&Evaluation> = evals
        .iter()
        .filter(|e| matches!(e.phase, Phase::Scan | Phase::Refine))
        .collect();
    fn ok(e: &&Evaluation) -> bool {
        e.status == EvalStatus::Ok
    }
    let (y0, y1) = y_range(
        pts.iter()
            .filter(|e| ok(e))
            .map(|e| e.ratio)
            .chain([1.0, result.ratio_at_opt]),
    );
    let fmin = pts.iter().map(|e| e.frequency).fold(result.f_opt, f64::min) / 1.5;
    let fmax = pts.iter().map(|e| e.frequency).fold(result.f_opt, f64::max) * 1.5;

    let root = SVGBackend::new(path, (900, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!(
                "T*/T*_steady vs f*  (A = {}, T*_steady = {:.3})",
                result.amplitude, result.refine.t_steady
            ),
            ("sans-serif", 22),
        )
        .margin(15)
        .x_label_area_size(50)
        .y_label_area_size(65)
        .build_cartesian_2d((fmin..fmax).log_scale(), y0..y1)
        .map_err(|e| err(e.to_string()))?;
    chart
        .configure_mesh()
        .x_desc("f* = f / shear rate (log scale)")
        .y_desc("T* / T*_steady")
        .x_label_formatter(&|v| format!("{v:.0e}"))
        .draw()
        .map_err(|e| err(e.to_string()))?;
    // Steady reference.
    chart
        .draw_series(LineSeries::new(
            vec![(fmin, 1.0), (fmax, 1.0)],
            BLACK.mix(0.3),
        ))
        .map_err(|e| err(e.to_string()))?;

    let mut scan: Vec<(f64, f64)> = pts
        .iter()
        .filter(|e| e.phase == Phase::Scan && ok(e))
        .map(|e| (e.frequency, e.ratio))
        .collect();
    scan.sort_by(|a, b| a.0.total_cmp(&b.0));
    chart
        .draw_series(LineSeries::new(scan.clone(), BLUE.stroke_width(2)))
        .map_err(|e| err(e.to_string()))?
        .label("scan")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE.stroke_width(2)));
    chart
        .draw_series(scan.iter().map(|&p| Circle::new(p, 4, BLUE.filled())))
        .map_err(|e| err(e.to_string()))?;
    let refine: Vec<(f64, f64)> = pts
        .iter()
        .filter(|e| e.phase == Phase::Refine && ok(e))
        .map(|e| (e.frequency, e.ratio))
        .collect();
    chart
        .draw_series(
            refine
                .iter()
                .map(|&p| Cross::new(p, 5, RED.stroke_width(2))),
        )
        .map_err(|e| err(e.to_string()))?
        .label("Brent refinement")
        .legend(|(x, y)| Cross::new((x + 10, y), 5, RED.stroke_width(2)));
    let failed: Vec<(f64, f64)> = pts
        .iter()
        .filter(|e| !ok(e))
        .map(|e| (e.frequency, y1 - 0.02 * (y1 - y0)))
        .collect();
    if !failed.is_empty() {
        chart
            .draw_series(
                failed
                    .iter()
                    .map(|&p| TriangleMarker::new(p, 6, BLACK.mix(0.5).filled())),
            )
            .map_err(|e| err(e.to_string()))?
            .label("penalized (failed / no crossing)")
            .legend(|(x, y)| TriangleMarker::new((x + 10, y), 6, BLACK.mix(0.5).filled()));
    }
    let green = RGBColor(0, 150, 0);
    chart
        .draw_series(DashedLineSeries::new(
            vec![(result.f_opt, y0), (result.f_opt, y1)],
            6,
            4,
            green.stroke_width(1),
        ))
        .map_err(|e| err(e.to_string()))?;
    chart
        .draw_series(std::iter::once(Circle::new(
            (result.f_opt, result.ratio_at_opt),
            9,
            green.stroke_width(3),
        )))
        .map_err(|e| err(e.to_string()))?
        .label(format!(
            "optimum f* = {:.4e}, ratio = {:.4}",
            result.f_opt, result.ratio_at_opt
        ))
        .legend(move |(x, y)| Circle::new((x + 10, y), 6, green.stroke_width(3)));
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .border_style(BLACK)
        .background_style(WHITE.mix(0.85))
        .draw()
        .map_err(|e| err(e.to_string()))?;
    root.present().map_err(|e| err(e.to_string()))
}

/// `sweep.svg`: three panels against f* (log axis), one curve per amplitude:
/// T*/T*_steady, V* and L*/R (the paper's Fig. 4a).
pub fn plot_sweep(path: &Path, result: &SweepResult) -> Result<(), ReportError> {
    let err = plot_err(path);
    let root = SVGBackend::new(path, (900, 1100)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let panels = root.split_evenly((3, 1));
    let mut amps: Vec<f64> = Vec::new();
    for p in &result.points {
        if !amps.contains(&p.amplitude) {
            amps.push(p.amplitude);
        }
    }
    let fmin = result
        .points
        .iter()
        .map(|e| e.frequency)
        .fold(f64::INFINITY, f64::min)
        / 1.5;
    let fmax = result
        .points
        .iter()
        .map(|e| e.frequency)
        .fold(0.0, f64::max)
        * 1.5;
    type Getter = fn(&Evaluation) -> Option<f64>;
    let quantities: [(&str, Getter); 3] = [
        ("T* / T*_steady", |e| {
            (e.status == EvalStatus::Ok).then_some(e.ratio)
        }),
        ("V* = L*/(T* Vmax)", |e| e.v_star),
        ("L* / R (radial path)", |e| {
            if e.status == EvalStatus::Ok {
                e.path_length
            } else {
                None
            }
        }),
    ];
    for (panel, (label, get)) in panels.iter().zip(quantities) {
        let (y0, y1) = y_range(result.points.iter().filter_map(get));
        let mut chart = ChartBuilder::on(panel)
            .caption(label, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(65)
            .build_cartesian_2d((fmin..fmax).log_scale(), y0..y1)
            .map_err(|e| err(e.to_string()))?;
        chart
            .configure_mesh()
            .x_desc("f* (log scale)")
            .y_desc(label)
            .x_label_formatter(&|v| format!("{v:.0e}"))
            .draw()
            .map_err(|e| err(e.to_string()))?;
        for (i, &a) in amps.iter().enumerate() {
            let color = Palette99::pick(i).to_rgba();
            let mut pts: Vec<(f64, f64)> = result
                .points
                .iter()
                .filter(|e| e.amplitude == a)
                .filter_map(|e| get(e).map(|v| (e.frequency, v)))
                .collect();
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            chart
                .draw_series(LineSeries::new(pts.clone(), color.stroke_width(2)))
                .map_err(|e| err(e.to_string()))?
                .label(format!("A = {a}"))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                });
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 3, color.filled())))
                .map_err(|e| err(e.to_string()))?;
        }
        chart
            .configure_series_labels()
            .border_style(BLACK)
            .background_style(WHITE.mix(0.85))
            .draw()
            .map_err(|e| err(e.to_string()))?;
    }
    root.present().map_err(|e| err(e.to_string()))
}
