//! The verifier's figures drawn with plotters: the before/after top views (SVG and PNG, metric axes, a scale
//! bar, a legend and a title; the true outlines drawn over the returns) and the title, range colour bar and
//! legend composited onto a lidar-on-camera overlay (the camera image stays raster, its size unchanged).

use std::collections::HashSet;

use image::RgbImage;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::plot::{draw_error, png_bytes, register_font, PlotError, FONT_FAMILY};

/// Width and height of a top view, pixels (the SVG's nominal size and the PNG's).
pub const TOP_VIEW_SIZE: (u32, u32) = (900, 900);
/// The legend entries of a top view (a test finds them in the SVG).
pub const NOMINAL_LABEL: &str = "nominal pose (before calibration)";
pub const CALIBRATED_LABEL: &str = "calibrated pose (after)";
pub const OUTLINE_LABEL: &str = "true target outline";
/// The legend entries of a lidar-on-camera overlay.
pub const OVERLAY_CALIBRATED_LABEL: &str = "calibrated rig (colour: range)";
pub const OVERLAY_NOMINAL_LABEL: &str = "nominal rig";
/// Ranges the overlay's colour bar spans; nearer or farther returns take its end colours.
pub const RANGE_NEAR_M: f64 = 3.0;
pub const RANGE_FAR_M: f64 = 23.0;

const NOMINAL_COLOUR: RGBColor = RGBColor(214, 39, 40);
const CALIBRATED_COLOUR: RGBColor = RGBColor(31, 90, 200);
const OUTLINE_COLOUR: RGBColor = RGBColor(0, 150, 60);
/// The nominal rig's crosses on a camera image: magenta, a colour the range ramp never takes.
pub const OVERLAY_NOMINAL_COLOUR: [u8; 3] = [255, 0, 255];

const MARGIN: u32 = 14;
const X_LABEL_AREA: u32 = 52;
const Y_LABEL_AREA: u32 = 64;

/// One lidar's top view: its returns in the vehicle frame (DIN 70000, metres) placed with the nominal and
/// with the calibrated pose, and the true target outlines.
#[derive(Debug, Clone)]
pub struct TopView {
    pub title: String,
    /// Vehicle `[x, y]` of every return with the nominal pose.
    pub nominal: Vec<[f64; 2]>,
    /// The same returns with the calibrated pose.
    pub calibrated: Vec<[f64; 2]>,
    /// Ground-truth outline segments, vehicle `[x, y]` end points.
    pub outlines: Vec<[[f64; 2]; 2]>,
    /// The region to show, vehicle `[x_min, x_max]` and `[y_min, y_max]` (widened to equal scales).
    pub x_range: [f64; 2],
    pub y_range: [f64; 2],
}

/// The plotted window: page-horizontal `h = −y` (the vehicle's left on the left), page-vertical `v = x`
/// (forward up), the same metres per pixel both ways in a plotting area of `plot_px`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Window {
    pub h: [f64; 2],
    pub v: [f64; 2],
}

const TITLE_FONT_PX: u32 = 19;

/// A rendered top view: the SVG text, the image, and where its plotting area lies (pixels) with the window
/// it shows.
#[derive(Debug, Clone)]
pub struct TopViewFigure {
    pub svg: String,
    pub image: RgbImage,
    pub window: Window,
    pub plot_px: PlotPx,
}

/// A plotting area's pixel columns and rows, each `[start, end)`.
pub type PlotPx = ([i32; 2], [i32; 2]);

impl TopView {
    /// The window shown in a plotting area of `plot_px` (width, height): the view's region, widened in one
    /// direction so that one metre is as long across the page as up it.
    pub fn window(&self, plot_px: (u32, u32)) -> Window {
        let (pw, ph) = (f64::from(plot_px.0.max(1)), f64::from(plot_px.1.max(1)));
        let (ch, cv) = (
            -(self.y_range[0] + self.y_range[1]) / 2.0,
            (self.x_range[0] + self.x_range[1]) / 2.0,
        );
        let span_h = (self.y_range[1] - self.y_range[0]).abs().max(1e-3);
        let span_v = (self.x_range[1] - self.x_range[0]).abs().max(1e-3);
        let m_per_px = (span_h / pw).max(span_v / ph);
        let (hh, hv) = (m_per_px * pw / 2.0, m_per_px * ph / 2.0);
        Window {
            h: [ch - hh, ch + hh],
            v: [cv - hv, cv + hv],
        }
    }

    /// The figure as SVG text and as an RGB image, both of [`TOP_VIEW_SIZE`].
    pub fn render(&self) -> Result<TopViewFigure, PlotError> {
        register_font()?;
        let mut svg = String::new();
        {
            let root = SVGBackend::with_string(&mut svg, TOP_VIEW_SIZE).into_drawing_area();
            draw_top_view(&root, self).map_err(draw_error)?;
            root.present().map_err(draw_error)?;
        }
        // plotters gives every disc `stroke="none" stroke-width="1"`: SVG's default, a third of the bytes.
        let svg = svg.replace(r#" stroke="none" stroke-width="1"/>"#, "/>");
        let (w, h) = TOP_VIEW_SIZE;
        let mut buf = vec![0u8; (w * h * 3) as usize];
        let (window, plot_px) = {
            let root = BitMapBackend::with_buffer(&mut buf, TOP_VIEW_SIZE).into_drawing_area();
            let placed = draw_top_view(&root, self).map_err(draw_error)?;
            root.present().map_err(draw_error)?;
            placed
        };
        let image = RgbImage::from_raw(w, h, buf)
            .ok_or_else(|| PlotError::Draw("buffer does not match the figure size".into()))?;
        Ok(TopViewFigure {
            svg,
            image,
            window,
            plot_px,
        })
    }

    /// [`Self::render`]'s SVG text and PNG bytes.
    pub fn render_svg_png(&self) -> Result<(String, Vec<u8>), PlotError> {
        let f = self.render()?;
        Ok((f.svg, png_bytes(&f.image, false)?))
    }
}

/// A length in metres as an axis label: as few decimals as the step needs.
fn fmt_m(v: f64) -> String {
    let s = format!("{v:.2}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".into()
    } else {
        s.to_string()
    }
}

/// The longest of 1, 2, 5 × 10ⁿ metres not over `max` (the scale bar's length).
fn scale_bar_m(max: f64) -> f64 {
    let mut best = 0.01;
    for e in -2..=3 {
        for m in [1.0, 2.0, 5.0] {
            let l = m * 10f64.powi(e);
            if l <= max {
                best = l;
            }
        }
    }
    best
}

/// `points` in page coordinates inside `w`, one per cell of `cell` metres.
fn thin(points: &[[f64; 2]], w: &Window, cell: f64) -> Vec<(f64, f64)> {
    let mut seen = HashSet::new();
    points
        .iter()
        .map(|p| (-p[1], p[0]))
        .filter(|&(h, v)| {
            (w.h[0]..=w.h[1]).contains(&h)
                && (w.v[0]..=w.v[1]).contains(&v)
                && seen.insert(((h / cell).round() as i64, (v / cell).round() as i64))
        })
        .collect()
}

type DrawResult<DB, T = ()> = Result<T, DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;

/// Draws the top view; returns the window shown and the plotting area's pixel ranges.
fn draw_top_view<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    view: &TopView,
) -> DrawResult<DB, (Window, PlotPx)> {
    root.fill(&WHITE)?;
    let area = root.titled(&view.title, (FONT_FAMILY, TITLE_FONT_PX))?;
    let (aw, ah) = area.dim_in_pixel();
    let plot_px = (
        aw.saturating_sub(2 * MARGIN + Y_LABEL_AREA),
        ah.saturating_sub(2 * MARGIN + X_LABEL_AREA),
    );
    let w = view.window(plot_px);
    let mut chart = ChartBuilder::on(&area)
        .margin(MARGIN)
        .x_label_area_size(X_LABEL_AREA)
        .y_label_area_size(Y_LABEL_AREA)
        .build_cartesian_2d(w.h[0]..w.h[1], w.v[0]..w.v[1])?;
    chart
        .configure_mesh()
        .x_desc("y (m), vehicle frame: + to the left")
        .y_desc("x (m), vehicle frame: forward")
        .x_label_formatter(&|h| fmt_m(-*h))
        .y_label_formatter(&|x| fmt_m(*x))
        .label_style((FONT_FAMILY, 14))
        .axis_desc_style((FONT_FAMILY, 15))
        .light_line_style(RGBColor(240, 240, 240))
        .bold_line_style(RGBColor(212, 212, 212))
        .draw()?;
    let (px, py) = chart.plotting_area().get_pixel_range();
    // One return per 2 × 2 pixels: the discs (radius 2) still cover every place a return lies, and the SVG
    // of a 100-scan recording stays a few hundred kB.
    let cell = 2.0 * (w.h[1] - w.h[0]) / f64::from((px.end - px.start).max(1));
    let nominal = thin(&view.nominal, &w, cell);
    let calibrated = thin(&view.calibrated, &w, cell);
    chart
        .draw_series(
            nominal
                .iter()
                .map(|&p| Circle::new(p, 2, NOMINAL_COLOUR.mix(0.55).filled())),
        )?
        .label(NOMINAL_LABEL)
        .legend(|(x, y)| Circle::new((x + 10, y), 4, NOMINAL_COLOUR.filled()));
    chart
        .draw_series(
            calibrated
                .iter()
                .map(|&p| Circle::new(p, 2, CALIBRATED_COLOUR.mix(0.55).filled())),
        )?
        .label(CALIBRATED_LABEL)
        .legend(|(x, y)| Circle::new((x + 10, y), 4, CALIBRATED_COLOUR.filled()));
    // The truth over the returns, one pixel wide: no return hides it, and it hides no return.
    chart
        .draw_series(view.outlines.iter().map(|[a, b]| {
            PathElement::new(
                vec![(-a[1], a[0]), (-b[1], b[0])],
                OUTLINE_COLOUR.stroke_width(1),
            )
        }))?
        .label(OUTLINE_LABEL)
        .legend(|(x, y)| {
            PathElement::new(vec![(x, y), (x + 20, y)], OUTLINE_COLOUR.stroke_width(1))
        });
    // The scale bar, bottom right.
    let span = w.h[1] - w.h[0];
    let len = scale_bar_m(span / 5.0);
    let (x1, y) = (w.h[1] - span * 0.04, w.v[0] + (w.v[1] - w.v[0]) * 0.04);
    let x0 = x1 - len;
    let tick = (w.v[1] - w.v[0]) * 0.008;
    chart.draw_series(std::iter::once(Rectangle::new(
        [
            (x0 - span * 0.015, y - tick * 2.0),
            (x1 + span * 0.015, y + tick * 6.0),
        ],
        WHITE.mix(0.85).filled(),
    )))?;
    chart.draw_series(
        [
            vec![(x0, y), (x1, y)],
            vec![(x0, y - tick), (x0, y + tick)],
            vec![(x1, y - tick), (x1, y + tick)],
        ]
        .into_iter()
        .map(|p| PathElement::new(p, BLACK.stroke_width(3))),
    )?;
    chart.draw_series(std::iter::once(Text::new(
        format!("{} m", fmt_m(len)),
        ((x0 + x1) / 2.0, y + tick * 1.5),
        TextStyle::from((FONT_FAMILY, 15).into_font()).pos(Pos::new(HPos::Center, VPos::Bottom)),
    )))?;
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .label_font((FONT_FAMILY, 15))
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK.mix(0.35))
        .draw()?;
    Ok((w, ([px.start, px.end], [py.start, py.end])))
}

/// A set of frame numbers as short text: `0–3, 5, 7–9`.
pub fn frame_list(frames: &[usize]) -> String {
    let mut v = frames.to_vec();
    v.sort_unstable();
    v.dedup();
    let mut parts = Vec::new();
    let mut i = 0;
    while i < v.len() {
        let mut j = i;
        while j + 1 < v.len() && v[j + 1] == v[j] + 1 {
            j += 1;
        }
        parts.push(if j == i {
            v[i].to_string()
        } else {
            format!("{}–{}", v[i], v[j])
        });
        i = j + 1;
    }
    parts.join(", ")
}

/// Where a return of `range_m` lies on the overlay's colour bar, 0 (near) to 1 (far).
pub fn range_t(range_m: f64) -> f64 {
    ((range_m - RANGE_NEAR_M) / (RANGE_FAR_M - RANGE_NEAR_M)).clamp(0.0, 1.0)
}

/// The colour bar's pixel box on an image of `size`: `[x0, y0, x1, y1]`, the far end at the top.
pub fn colour_bar_box(size: (u32, u32)) -> [i32; 4] {
    let (w, h) = (size.0 as i32, size.1 as i32);
    let height = (h / 3).clamp(40, 220);
    [w - 30, 56, w - 16, 56 + height]
}

/// Draws the title strip, the range colour bar (right) and the legend of the two calibrations (bottom left)
/// onto a lidar-on-camera overlay, in place.
pub fn decorate_overlay(img: &mut RgbImage, title: &str) -> Result<(), PlotError> {
    register_font()?;
    let (w, h) = img.dimensions();
    let root = BitMapBackend::with_buffer(img.as_mut(), (w, h)).into_drawing_area();
    decorate(&root, title, (w, h)).map_err(draw_error)?;
    root.present().map_err(draw_error)?;
    Ok(())
}

fn decorate<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    (w, h): (u32, u32),
) -> DrawResult<DB> {
    let (wi, hi) = (w as i32, h as i32);
    let white = |px: u32| TextStyle::from((FONT_FAMILY, px).into_font()).color(&WHITE);
    root.draw(&Rectangle::new(
        [(0, 0), (wi, 24)],
        BLACK.mix(0.65).filled(),
    ))?;
    root.draw(&Text::new(title.to_string(), (8, 5), white(14)))?;
    // The colour bar: far at the top, near at the bottom, labelled on its left.
    let [x0, y0, x1, y1] = colour_bar_box((w, h));
    root.draw(&Rectangle::new(
        [(x0 - 52, y0 - 26), (wi - 4, y1 + 10)],
        BLACK.mix(0.55).filled(),
    ))?;
    root.draw(&Text::new("range", (x0 - 46, y0 - 22), white(13)))?;
    for y in y0..y1 {
        let t = f64::from(y1 - 1 - y) / f64::from((y1 - y0 - 1).max(1));
        let [r, g, b] = super::draw::ramp(t);
        root.draw(&Rectangle::new(
            [(x0, y), (x1, y + 1)],
            RGBColor(r, g, b).filled(),
        ))?;
    }
    let right = |px: u32| white(px).pos(Pos::new(HPos::Right, VPos::Center));
    for (t, text) in [
        (1.0, format!("{} m", fmt_m(RANGE_FAR_M))),
        (
            0.5,
            format!("{} m", fmt_m((RANGE_NEAR_M + RANGE_FAR_M) / 2.0)),
        ),
        (0.0, format!("{} m", fmt_m(RANGE_NEAR_M))),
    ] {
        let y = y1 - 1 - (t * f64::from(y1 - y0 - 1)).round() as i32;
        root.draw(&Text::new(text, (x0 - 5, y), right(12)))?;
    }
    // The legend of the two calibrations.
    let (lx, ly) = (6, hi - 50);
    root.draw(&Rectangle::new(
        [(lx, ly), (lx + 232, hi - 6)],
        BLACK.mix(0.55).filled(),
    ))?;
    let [r, g, b] = super::draw::ramp(0.5);
    root.draw(&Circle::new(
        (lx + 12, ly + 12),
        3,
        RGBColor(r, g, b).filled(),
    ))?;
    root.draw(&Text::new(
        OVERLAY_CALIBRATED_LABEL,
        (lx + 24, ly + 12),
        white(13).pos(Pos::new(HPos::Left, VPos::Center)),
    ))?;
    let [r, g, b] = OVERLAY_NOMINAL_COLOUR;
    let m = RGBColor(r, g, b);
    let (cx, cy) = (lx + 12, ly + 32);
    root.draw(&PathElement::new(vec![(cx - 3, cy), (cx + 3, cy)], m))?;
    root.draw(&PathElement::new(vec![(cx, cy - 3), (cx, cy + 3)], m))?;
    root.draw(&Text::new(
        OVERLAY_NOMINAL_LABEL,
        (lx + 24, cy),
        white(13).pos(Pos::new(HPos::Left, VPos::Center)),
    ))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn view() -> TopView {
        TopView {
            title: "lidar_left — frames 0–2".into(),
            nominal: vec![[5.0, 1.0], [5.0, 1.0001], [6.0, -1.0], [100.0, 0.0]],
            calibrated: vec![[5.05, 1.0], [6.05, -1.0]],
            outlines: vec![[[5.0, 0.0], [5.0, 2.0]]],
            x_range: [3.0, 9.0],
            y_range: [-3.0, 3.0],
        }
    }

    #[test]
    fn the_window_has_one_scale_and_forward_up_left_left() {
        let v = view();
        let w = v.window((700, 500));
        let (sh, sv) = ((w.h[1] - w.h[0]) / 700.0, (w.v[1] - w.v[0]) / 500.0);
        assert!((sh / sv - 1.0).abs() < 1e-12, "{sh} vs {sv} m/px");
        // It holds the region asked for, centred on it.
        assert!(
            w.v[0] <= 3.0 && w.v[1] >= 9.0 && w.h[0] <= -3.0 && w.h[1] >= 3.0,
            "{w:?}"
        );
        assert!(((w.v[0] + w.v[1]) / 2.0 - 6.0).abs() < 1e-12);
        // Page x is −y: a point on the vehicle's left (y > 0) is left of one on its right.
        let left = thin(&[[5.0, 2.0]], &w, 1e-3)[0].0;
        let right = thin(&[[5.0, -2.0]], &w, 1e-3)[0].0;
        assert!(left < right);
    }

    #[test]
    fn thinning_keeps_one_return_per_cell_and_drops_the_outside() {
        let v = view();
        let w = v.window((700, 700));
        assert_eq!(thin(&v.nominal, &w, 0.01).len(), 2);
        assert_eq!(thin(&v.nominal, &w, 1e-6).len(), 3);
    }

    #[test]
    fn the_top_view_has_its_legend_title_scale_and_size() {
        let f = view().render().unwrap();
        for text in [
            NOMINAL_LABEL,
            CALIBRATED_LABEL,
            OUTLINE_LABEL,
            "frames 0–2",
            "1 m",
        ] {
            assert!(f.svg.contains(text), "{text} not in the SVG");
        }
        assert!(f.svg.contains(r#"width="900""#) && f.svg.contains(r#"height="900""#));
        assert_eq!(f.image.dimensions(), TOP_VIEW_SIZE);
        // The drawn area has one scale: metres per pixel across as up.
        let (px, py) = f.plot_px;
        let sh = (f.window.h[1] - f.window.h[0]) / f64::from(px[1] - px[0]);
        let sv = (f.window.v[1] - f.window.v[0]) / f64::from(py[1] - py[0]);
        assert!((sh / sv - 1.0).abs() < 0.01, "{sh} vs {sv} m/px");
        // The outline is drawn over the returns: at the return on it, (x, y) = (5, 1), the outline's colour.
        let to_px = |x: f64, y: f64| {
            (
                px[0] + ((-y - f.window.h[0]) / sh).round() as i32,
                py[0] + ((f.window.v[1] - x) / sv).round() as i32,
            )
        };
        let (cx, cy) = to_px(5.0, 1.0);
        let colour_near = |c: [u8; 3]| {
            (cx - 1..=cx + 1)
                .flat_map(|x| (cy - 1..=cy + 1).map(move |y| (x as u32, y as u32)))
                .any(|(x, y)| f.image.get_pixel(x, y).0 == c)
        };
        assert!(
            colour_near([0, 150, 60]),
            "no outline pixel over the return at ({cx}, {cy})"
        );
        // And the return beside it, off the outline, is drawn (the nominal colour blended on white).
        let (cx, cy) = to_px(6.0, -1.0);
        let p = f.image.get_pixel(cx as u32, cy as u32).0;
        assert!(
            p[0] > p[1] + 60 && p[0] > p[2] + 60,
            "{p:?} at ({cx}, {cy})"
        );
    }

    #[test]
    fn scale_bars_and_frame_lists_read_well() {
        assert_eq!(scale_bar_m(1.3), 1.0);
        assert_eq!(scale_bar_m(4.9), 2.0);
        assert_eq!(scale_bar_m(0.6), 0.5);
        assert_eq!(frame_list(&[3, 0, 1, 2, 5, 7, 8, 9]), "0–3, 5, 7–9");
        assert_eq!(frame_list(&[4]), "4");
        assert_eq!(fmt_m(-0.0), "0");
        assert_eq!(fmt_m(2.5), "2.5");
    }

    #[test]
    fn an_overlay_keeps_its_size_and_gets_the_colour_bar() {
        let mut img = RgbImage::new(720, 576);
        decorate_overlay(&mut img, "lidar_left on camera — frame 000003").unwrap();
        assert_eq!(img.dimensions(), (720, 576));
        let [x0, y0, x1, y1] = colour_bar_box((720, 576));
        let mid = ((x0 + x1) / 2) as u32;
        assert_eq!(
            img.get_pixel(mid, y0 as u32).0,
            super::super::draw::ramp(1.0)
        );
        assert_eq!(
            img.get_pixel(mid, (y1 - 1) as u32).0,
            super::super::draw::ramp(0.0)
        );
        // The title's white text in its strip (the image was black).
        let lit = (0..720)
            .flat_map(|x| (0..24).map(move |y| (x, y)))
            .filter(|&(x, y)| img.get_pixel(x, y).0[0] > 128)
            .count();
        assert!(lit > 50, "{lit} title pixels");
        assert_eq!(range_t(RANGE_NEAR_M - 1.0), 0.0);
        assert_eq!(range_t(RANGE_FAR_M + 1.0), 1.0);
    }
}
