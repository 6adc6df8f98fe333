//! Report pictures of a relocalization job and of a benchmark: the reference, the first and final
//! frames and their red/cyan overlays on the reference (grey where they agree, red and cyan
//! fringes where an edge moved), AFD (log scale) and true error per iteration, the estimated
//! camera path from above and from the side.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use acr_controller::JobReport;
use acr_protocol::png::{self, PngError};
use acr_protocol::{Pose, RgbImage};
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;

/// The font for the plots' text: Debian's `fonts-dejavu-core` (installed by `ops/setup.sh --tests`).
pub const FONT_PATH: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";
const FONT_FAMILY: &str = "sans-serif";
const PLOT_SIZE: (u32, u32) = (800, 500);
const PATH_SIZE: (u32, u32) = (1200, 560);
const CAPTION_PX: u32 = 24;
const LABEL_PX: u32 = 16;
const MARGIN_PX: u32 = 12;
const AXIS_AREA_PX: u32 = 50;
const POINT_PX: u32 = 4;
/// A series whose values all coincide still gets an axis this wide (relative, or absolute at 0).
const MIN_SPAN: f64 = 1e-3;
const M_TO_MM: f64 = 1e3;
/// The AFD axis reaches this factor beyond the smallest and largest value.
const LOG_PAD: f64 = 1.5;
/// At most this many iteration ticks (beyond, plotters thins them out, still whole numbers).
const MAX_ITERATION_TICKS: usize = 31;

/// Why a picture was not drawn or written.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// The folder could not be made.
    #[error(transparent)]
    Io(#[from] std::io::Error),
    /// A picture's file could not be written.
    #[error("writing {}", path.display())]
    Write {
        /// The picture.
        path: PathBuf,
        /// What the image codec said.
        #[source]
        source: png::ImageError,
    },
    /// A picture's pixels do not make an image.
    #[error("writing {}: {what}", path.display())]
    Pixels {
        /// The picture.
        path: PathBuf,
        /// What is wrong with them.
        what: String,
    },
    /// The reference and the frame of an overlay differ in size.
    #[error("reference is {}x{}, frame {}x{}: no overlay", reference.0, reference.1, frame.0, frame.1)]
    Sizes {
        /// The reference's width and height.
        reference: (u32, u32),
        /// The frame's.
        frame: (u32, u32),
    },
    /// There is no font for the plots' text.
    #[error("no font for the plots: {0}")]
    NoFont(String),
    /// Plotting failed.
    #[error("{0}")]
    Plot(String),
}

/// Write `img` to `path` as PNG.
fn write_png(path: &Path, img: &RgbImage) -> Result<(), ReportError> {
    png::write_rgb(path, img).map_err(|e| match e {
        PngError::Image { source, .. } => ReportError::Write { path: path.to_path_buf(), source },
        PngError::Content { what, .. } => ReportError::Pixels { path: path.to_path_buf(), what },
    })
}

/// What the pictures of one job are drawn from.
pub struct JobPictures<'a> {
    /// The reference image.
    pub reference: &'a RgbImage,
    /// The job's first frame (before any motion).
    pub initial: Option<&'a RgbImage>,
    /// The job's latest frame.
    pub last: Option<&'a RgbImage>,
    /// The job's report: AFD and true error per iteration.
    pub report: &'a JobReport,
    /// `ref_from_cur` of each estimate acted on: the camera centres seen from the reference.
    pub estimates: &'a [Pose],
}

/// Write the job's pictures into `dir`; returns the files written.
pub fn write_job_pictures(dir: &Path, p: &JobPictures) -> Result<Vec<PathBuf>, ReportError> {
    std::fs::create_dir_all(dir)?;
    let mut written = Vec::new();
    let mut save = |name: &str, img: &RgbImage| -> Result<(), ReportError> {
        let path = dir.join(name);
        write_png(&path, img)?;
        written.push(path);
        Ok(())
    };
    save("reference.png", p.reference)?;
    if let Some(initial) = p.initial {
        save("initial.png", initial)?;
        save("overlay_initial.png", &overlay(p.reference, initial)?)?;
    }
    if let Some(last) = p.last {
        save("final.png", last)?;
        save("overlay_final.png", &overlay(p.reference, last)?)?;
    }
    let history = &p.report.history;
    let afd: Vec<(u32, f64)> = history.iter().map(|h| (h.iteration, h.afd_px)).collect();
    if !afd.is_empty() {
        let title = format!("{}: AFD per iteration", p.report.strategy);
        save("afd.png", &plot(PLOT_SIZE, |area| afd_chart(area, &title, &afd))?)?;
    }
    let true_mm: Vec<(f64, f64)> =
        history.iter().filter_map(|h| Some((h.iteration as f64, h.true_error_mm?))).collect();
    let true_deg: Vec<(f64, f64)> =
        history.iter().filter_map(|h| Some((h.iteration as f64, h.true_error_deg?))).collect();
    if !true_mm.is_empty() {
        save(
            "error.png",
            &plot(PLOT_SIZE, |area| {
                let (top, bottom) = area.split_vertically(PLOT_SIZE.1 / 2);
                line_chart(&top, "true pose error (sim)", "translation (mm)", &[("mm", &true_mm)])?;
                line_chart(&bottom, "", "rotation (deg)", &[("deg", &true_deg)])
            })?,
        )?;
    }
    if !p.estimates.is_empty() {
        save("path.png", &plot(PATH_SIZE, |area| camera_path(area, p.estimates))?)?;
    }
    Ok(written)
}

/// One benchmark episode, for the comparison plot.
pub struct EpisodePoint {
    /// Iterations the episode took.
    pub iterations: u32,
    /// Its true final error (sim), millimetres.
    pub final_error_mm: Option<f64>,
    /// Whether it converged.
    pub converged: bool,
}

/// Per strategy: iterations and true final error per episode, side by side.
pub fn write_bench_plot(path: &Path, strategy: &str, episodes: &[EpisodePoint]) -> Result<(), ReportError> {
    let iterations: Vec<(f64, f64)> =
        episodes.iter().enumerate().map(|(i, e)| ((i + 1) as f64, e.iterations as f64)).collect();
    let errors: Vec<(f64, f64)> =
        episodes.iter().enumerate().filter_map(|(i, e)| Some(((i + 1) as f64, e.final_error_mm?))).collect();
    let converged = episodes.iter().filter(|e| e.converged).count();
    let title = format!("{strategy}: {converged}/{} converged", episodes.len());
    let img = plot(PLOT_SIZE, |area| {
        let (left, right) = area.split_horizontally(PLOT_SIZE.0 / 2);
        scatter_chart(&left, &title, "episode", "iterations", &iterations)?;
        scatter_chart(&right, "", "episode", "final error (mm)", &errors)
    })?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    write_png(path, &img)
}

/// The reference's luminance in red, the frame's in green and blue: grey where the two agree, a
/// red fringe where only the reference has an edge and a cyan one where only the frame has it.
pub fn overlay(reference: &RgbImage, frame: &RgbImage) -> Result<RgbImage, ReportError> {
    if (reference.width, reference.height) != (frame.width, frame.height) {
        return Err(ReportError::Sizes {
            reference: (reference.width, reference.height),
            frame: (frame.width, frame.height),
        });
    }
    let data = reference
        .data
        .chunks_exact(RgbImage::CHANNELS)
        .zip(frame.data.chunks_exact(RgbImage::CHANNELS))
        .flat_map(|(r, f)| {
            let (a, b) = (luminance(r), luminance(f));
            [a, b, b]
        })
        .collect();
    Ok(RgbImage { width: reference.width, height: reference.height, data })
}

/// Rec. 601 luma of an RGB8 pixel.
fn luminance(p: &[u8]) -> u8 {
    let y = 0.299 * f64::from(p[0]) + 0.587 * f64::from(p[1]) + 0.114 * f64::from(p[2]);
    y.round().clamp(0.0, 255.0) as u8
}

/// Register the plots' font once per process.
fn font() -> Result<(), ReportError> {
    static FONT: OnceLock<Result<(), String>> = OnceLock::new();
    FONT.get_or_init(|| {
        let bytes =
            std::fs::read(FONT_PATH).map_err(|e| format!("{FONT_PATH}: {e} (Debian package fonts-dejavu-core)"))?;
        // Registered fonts live as long as the process; this is the one copy.
        let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
        plotters::style::register_font(FONT_FAMILY, FontStyle::Normal, bytes)
            .map_err(|_| format!("{FONT_PATH}: not a font"))
    })
    .clone()
    .map_err(ReportError::NoFont)
}

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;
type DrawResult = Result<(), Box<dyn std::error::Error>>;

/// Draw on a white canvas of `size` and return it as an image.
fn plot(size: (u32, u32), draw: impl FnOnce(&Area) -> DrawResult) -> Result<RgbImage, ReportError> {
    font()?;
    let mut buffer = vec![u8::MAX; (size.0 * size.1 * 3) as usize];
    {
        let area = BitMapBackend::with_buffer(&mut buffer, size).into_drawing_area();
        area.fill(&WHITE).map_err(|e| ReportError::Plot(e.to_string()))?;
        draw(&area).map_err(|e| ReportError::Plot(format!("drawing a plot: {e}")))?;
        area.present().map_err(|e| ReportError::Plot(e.to_string()))?;
    }
    Ok(RgbImage { width: size.0, height: size.1, data: buffer })
}

/// A range around `values` with a little room, never empty.
fn span(values: impl Iterator<Item = f64>) -> std::ops::Range<f64> {
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
    if !lo.is_finite() {
        return 0.0..1.0;
    }
    let pad = ((hi - lo) * 0.05).max(MIN_SPAN * lo.abs().max(hi.abs()).max(1.0));
    (lo - pad)..(hi + pad)
}

type Chart<'a, 'b> = ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// A captioned chart over `x` by `y` with labelled axes, in the one style of every report plot.
fn axes<'a, 'b>(
    area: &'a Area<'b>,
    title: &str,
    x_label: &str,
    y_label: &str,
    x: std::ops::Range<f64>,
    y: std::ops::Range<f64>,
) -> Result<Chart<'a, 'b>, Box<dyn std::error::Error>> {
    let mut chart = ChartBuilder::on(area)
        .caption(title, (FONT_FAMILY, CAPTION_PX))
        .margin(MARGIN_PX)
        .x_label_area_size(AXIS_AREA_PX)
        .y_label_area_size(AXIS_AREA_PX + MARGIN_PX)
        .build_cartesian_2d(x, y)?;
    chart.configure_mesh().x_desc(x_label).y_desc(y_label).label_style((FONT_FAMILY, LABEL_PX)).draw()?;
    Ok(chart)
}

fn line_chart(area: &Area, title: &str, y_label: &str, series: &[(&str, &[(f64, f64)])]) -> DrawResult {
    let x = span(series.iter().flat_map(|(_, s)| s.iter().map(|p| p.0)));
    let y = span(series.iter().flat_map(|(_, s)| s.iter().map(|p| p.1)).chain([0.0]));
    let mut chart = axes(area, title, "iteration", y_label, x, y)?;
    for (i, (_, points)) in series.iter().enumerate() {
        let color = Palette99::pick(i).to_rgba();
        chart.draw_series(LineSeries::new(points.iter().copied(), color.stroke_width(2)))?;
        chart.draw_series(points.iter().map(|&p| Circle::new(p, POINT_PX, color.filled())))?;
    }
    Ok(())
}

/// AFD per iteration on a log scale (it falls by orders of magnitude), whole iterations on x.
fn afd_chart(area: &Area, title: &str, points: &[(u32, f64)]) -> DrawResult {
    let last = points.iter().map(|p| p.0).max().unwrap_or(0);
    let positive = || points.iter().map(|p| p.1).filter(|v| *v > 0.0);
    let lo = positive().fold(f64::INFINITY, f64::min);
    let hi = positive().fold(f64::NEG_INFINITY, f64::max);
    let (lo, hi) =
        if lo.is_finite() { (lo / LOG_PAD, (hi * LOG_PAD).max(lo * LOG_PAD * LOG_PAD)) } else { (0.1, 10.0) };
    let mut chart = ChartBuilder::on(area)
        .caption(title, (FONT_FAMILY, CAPTION_PX))
        .margin(MARGIN_PX)
        .x_label_area_size(AXIS_AREA_PX)
        .y_label_area_size(AXIS_AREA_PX + MARGIN_PX)
        .build_cartesian_2d(0..last + 1, (lo..hi).log_scale())?;
    chart
        .configure_mesh()
        .x_desc("iteration")
        .y_desc("AFD (px, log scale)")
        .x_labels(usize::try_from(last + 2).unwrap_or(usize::MAX).min(MAX_ITERATION_TICKS))
        .label_style((FONT_FAMILY, LABEL_PX))
        .draw()?;
    let color = Palette99::pick(0).to_rgba();
    let shown: Vec<(u32, f64)> = points.iter().copied().filter(|p| p.1 > 0.0).collect();
    chart.draw_series(LineSeries::new(shown.iter().copied(), color.stroke_width(2)))?;
    chart.draw_series(shown.iter().map(|&p| Circle::new(p, POINT_PX, color.filled())))?;
    Ok(())
}

fn scatter_chart(area: &Area, title: &str, x_label: &str, y_label: &str, points: &[(f64, f64)]) -> DrawResult {
    let x = span(points.iter().map(|p| p.0));
    let y = span(points.iter().map(|p| p.1).chain([0.0]));
    let mut chart = axes(area, title, x_label, y_label, x, y)?;
    chart.draw_series(points.iter().map(|&p| Circle::new(p, POINT_PX, BLUE.filled())))?;
    Ok(())
}

/// A view of 3D camera centres on a plane.
struct Projection {
    title: &'static str,
    x_label: &'static str,
    y_label: &'static str,
    project: fn(&[f64; 3]) -> (f64, f64),
}

/// Camera centres (the translation of `ref_from_cur`, in millimetres) in the reference camera's
/// frame, from above (x right, z forward) and from the side (z forward, -y up); the reference
/// camera sits at the origin.
fn camera_path(area: &Area, estimates: &[Pose]) -> DrawResult {
    let centres: Vec<[f64; 3]> = estimates.iter().map(|p| p.translation.map(|v| v * M_TO_MM)).collect();
    let (left, right) = area.split_horizontally(PATH_SIZE.0 / 2);
    let views = [
        (
            &left,
            Projection {
                title: "camera path from above",
                x_label: "x (mm)",
                y_label: "z (mm)",
                project: |c| (c[0], c[2]),
            },
        ),
        (
            &right,
            Projection {
                title: "camera path from the side",
                x_label: "z (mm)",
                y_label: "-y, up (mm)",
                project: |c| (c[2], -c[1]),
            },
        ),
    ];
    for (area, Projection { title, x_label, y_label, project }) in views {
        let points: Vec<(f64, f64)> = centres.iter().map(project).collect();
        let x = span(points.iter().map(|p| p.0).chain([0.0]));
        let y = span(points.iter().map(|p| p.1).chain([0.0]));
        let mut chart = axes(area, title, x_label, y_label, x, y)?;
        chart.draw_series(LineSeries::new(points.iter().copied(), BLUE.stroke_width(2)))?;
        chart.draw_series(points.iter().map(|&p| Circle::new(p, POINT_PX, BLUE.filled())))?;
        if let Some(&start) = points.first() {
            chart.draw_series([Circle::new(start, POINT_PX * 2, GREEN.filled())])?;
        }
        chart.draw_series([Cross::new((0.0, 0.0), POINT_PX * 2, RED.stroke_width(3))])?;
    }
    Ok(())
}
