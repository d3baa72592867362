//! The figures: `sff_twin campbell`, `sff_twin modes` and the time-history plot.
//!
//! Each figure is checked as a file (SVG parses as XML with an `<svg>` root of the requested
//! size and holds one curve per requested series, with the points it was given; PNG has the
//! signature, the requested size, is not blank and shows the curve colours) and against the
//! physics it draws: the Campbell curves start on the exact frequencies at rest and obey the
//! ordering MODEL.md §4.2 proves (stiffening never lowers a frequency, softening never raises
//! one), the first cantilever mode shape matches the textbook closed form, and an unstable
//! range in the data is shaded and labelled in the figure. Bad flags give exit status 2 and
//! one line naming the flag, the allowed range and the value.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use sff_twin::config::Config;
use sff_twin::model::{ArmParams, Boundary, Centrifugal, exact_modes, exact_spectrum};
use sff_twin::plot::{
    CampbellCurves, CampbellDiagram, ModeShapes, PlotFile, SERIES_COLOURS, SHAPE_SAMPLES,
    SpeedRange, TimeHistory, UNSTABLE_COLOUR, campbell, time_history,
};

/// A scratch directory for this test, removed when dropped.
struct Scratch(PathBuf);

impl Scratch {
    fn new(name: &str) -> Self {
        let dir =
            std::env::temp_dir().join(format!("sff_twin_plots_{}_{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Self(dir)
    }

    fn file(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn sff_twin(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sff_twin"))
        .args(args)
        .output()
        .expect("run sff_twin")
}

fn ok(args: &[&str]) {
    let out = sff_twin(args);
    assert!(
        out.status.success(),
        "sff_twin {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// `#RRGGBB` as the SVG backend writes a colour.
fn hex(c: plotters::style::RGBColor) -> String {
    format!("#{:02X}{:02X}{:02X}", c.0, c.1, c.2)
}

/// The parsed SVG file and its polylines as (stroke, points).
struct Svg {
    text: String,
}

impl Svg {
    fn load(path: &Path, width: u32, height: u32) -> Self {
        let text = std::fs::read_to_string(path).unwrap();
        {
            let doc = roxmltree::Document::parse(&text).expect("SVG is well-formed XML");
            let root = doc.root_element();
            assert_eq!(root.tag_name().name(), "svg");
            assert_eq!(root.attribute("width"), Some(width.to_string().as_str()));
            assert_eq!(root.attribute("height"), Some(height.to_string().as_str()));
        }
        Self { text }
    }

    fn doc(&self) -> roxmltree::Document<'_> {
        roxmltree::Document::parse(&self.text).unwrap()
    }

    fn polylines(&self) -> Vec<(String, Vec<(f64, f64)>)> {
        self.doc()
            .descendants()
            .filter(|n| n.has_tag_name("polyline"))
            .map(|n| {
                let pts = n
                    .attribute("points")
                    .unwrap()
                    .split_whitespace()
                    .map(|p| {
                        let (x, y) = p.split_once(',').unwrap();
                        (x.parse().unwrap(), y.parse().unwrap())
                    })
                    .collect();
                (n.attribute("stroke").unwrap_or("").to_string(), pts)
            })
            .collect()
    }

    fn texts(&self) -> Vec<String> {
        self.doc()
            .descendants()
            .filter(|n| n.has_tag_name("text"))
            .map(|n| n.text().unwrap_or("").to_string())
            .collect()
    }

    fn has_text(&self, want: &str) -> bool {
        self.texts().iter().any(|t| t.contains(want))
    }

    /// Polylines of `colour` with at least `min_points` vertices.
    fn curves(&self, colour: &str, min_points: usize) -> Vec<Vec<(f64, f64)>> {
        self.polylines()
            .into_iter()
            .filter(|(c, p)| c == colour && p.len() >= min_points)
            .map(|(_, p)| p)
            .collect()
    }
}

/// A decoded 8-bit RGB PNG.
struct Png {
    width: u32,
    height: u32,
    rgb: Vec<u8>,
}

impl Png {
    fn load(path: &Path) -> Self {
        let bytes = std::fs::read(path).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "PNG signature");
        let mut reader = png::Decoder::new(std::io::Cursor::new(bytes))
            .read_info()
            .unwrap();
        let mut rgb = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut rgb).unwrap();
        assert_eq!(info.color_type, png::ColorType::Rgb);
        assert_eq!(info.bit_depth, png::BitDepth::Eight);
        rgb.truncate(info.buffer_size());
        Self {
            width: info.width,
            height: info.height,
            rgb,
        }
    }

    fn pixels(&self) -> impl Iterator<Item = [u8; 3]> + '_ {
        self.rgb.chunks_exact(3).map(|p| [p[0], p[1], p[2]])
    }

    fn count(&self, c: plotters::style::RGBColor) -> usize {
        self.pixels().filter(|p| *p == [c.0, c.1, c.2]).count()
    }

    fn non_white_share(&self) -> f64 {
        let n = self.pixels().filter(|p| *p != [255, 255, 255]).count();
        n as f64 / (self.width * self.height) as f64
    }
}

#[test]
fn campbell_svg_has_a_solid_and_a_dashed_curve_per_mode_starting_on_the_exact_roots() {
    let dir = Scratch::new("campbell_svg");
    let out = dir.file("campbell.svg");
    let out_s = out.to_str().unwrap();
    ok(&[
        "campbell",
        "--max-speed",
        "100",
        "--out",
        out_s,
        "--modes",
        "3",
        "--elements",
        "12",
        "--points",
        "41",
        "--size",
        "800x600",
    ]);
    let svg = Svg::load(&out, 800, 600);
    for (k, colour) in SERIES_COLOURS.iter().enumerate() {
        let c = hex(*colour);
        let solid = svg.curves(&c, 41);
        let dashes = svg
            .polylines()
            .into_iter()
            .filter(|(s, p)| *s == c && p.len() < 10)
            .count();
        if k < 3 {
            // Stiffening only: one unbroken curve through the 41 speeds (stable throughout).
            assert_eq!(solid.len(), 1, "mode {} solid curves", k + 1);
            assert_eq!(solid[0].len(), 41);
            // With softening: the dashes of one curve, plus the legend swatch's none
            // (swatches are filled rectangles).
            assert!(dashes >= 20, "mode {}: {dashes} dashes", k + 1);
            assert!(svg.has_text(&format!("mode {}", k + 1)));
        } else {
            assert!(solid.is_empty() && dashes == 0, "mode {} drawn", k + 1);
        }
    }
    for want in [
        "hub speed Ω [rad/s]",
        "natural frequency f [Hz]",
        "stiffening only (ε = 0), solid",
        "with softening (ε = 1), dashed",
        "exact at rest",
        "both models stable for Ω in 0 to 100 rad/s",
        "free-motor boundary (FEM, 12 elements)",
    ] {
        assert!(
            svg.has_text(want),
            "missing text `{want}`: {:?}",
            svg.texts()
        );
    }
    // The exact frequencies at rest are marked where the FEM curves start: within a pixel
    // (12 elements put the FEM roots within 1e-4 relative of the exact ones, far below a
    // pixel of this axis).
    let doc = svg.doc();
    let mut marks: Vec<(f64, f64)> = doc
        .descendants()
        .filter(|n| n.has_tag_name("circle"))
        .map(|n| {
            (
                n.attribute("cx").unwrap().parse().unwrap(),
                n.attribute("cy").unwrap().parse().unwrap(),
            )
        })
        .collect();
    let x0 = svg.curves(&hex(SERIES_COLOURS[0]), 41)[0][0].0;
    marks.retain(|m| m.0 == x0);
    assert_eq!(marks.len(), 3, "one mark per mode on the Ω = 0 axis");
    for (k, colour) in SERIES_COLOURS[..3].iter().enumerate() {
        let start = svg.curves(&hex(*colour), 41)[0][0];
        assert!(
            marks.iter().any(|m| (m.1 - start.1).abs() <= 1.0),
            "mode {}: curve starts at {start:?}, marks {marks:?}",
            k + 1
        );
    }
}

#[test]
fn campbell_png_has_the_requested_size_and_shows_every_curve_colour() {
    let dir = Scratch::new("campbell_png");
    let out = dir.file("campbell.png");
    ok(&[
        "campbell",
        "--max-speed",
        "60",
        "--out",
        out.to_str().unwrap(),
        "--modes",
        "4",
        "--elements",
        "10",
        "--points",
        "31",
        "--size",
        "640x480",
        "--boundary",
        "locked-hub",
    ]);
    let png = Png::load(&out);
    assert_eq!((png.width, png.height), (640, 480));
    let share = png.non_white_share();
    // Axes, grid, text and eight curves cover several percent of the picture; a blank or
    // text-only figure stays well below.
    assert!(share > 0.05, "non-white share {share}");
    for (k, c) in SERIES_COLOURS[..4].iter().enumerate() {
        let n = png.count(*c);
        // A 2 px line across the plot is > 1000 pixels; the legend swatch alone is 24×10.
        assert!(n > 600, "mode {}: {n} pixels of its colour", k + 1);
    }
    assert_eq!(png.count(SERIES_COLOURS[4]), 0, "a fifth mode is not drawn");
    // Stable throughout: no instability marking in full red.
    assert_eq!(png.count(UNSTABLE_COLOUR), 0);
}

#[test]
fn campbell_data_obeys_the_orderings_of_model_md_4_2() {
    // K(Ω) = Kb + Ω²G (G ⪰ 0) and, with softening, minus Ω²Mw (Mw ⪰ 0), M fixed: by
    // Courant–Fischer each stiffening frequency is non-decreasing in Ω and each softening
    // frequency lies at or below the stiffening one at the same speed. At Ω = 0 both equal
    // the FEM roots, which converge to the exact ones like N⁻⁴: at N = 20 the worst of these
    // 16 (locked hub, mode 4) is measured 2.0e-5 relative, the others below.
    const ROUNDING_SLACK: f64 = 1e-12;
    const FEM_VS_EXACT_20_ELEMENTS: f64 = 5e-5;
    let arm = ArmParams::default();
    for boundary in Boundary::ALL {
        let d = CampbellDiagram::compute(&arm, boundary, 150.0, 4, 20, 31).unwrap();
        assert_eq!(d.boundary, boundary);
        // A valid arm never loses stability (fem/modal.rs: G − Mw ⪰ 0 on clamped fields).
        assert!(d.stiffening.unstable.is_empty() && d.softening.unstable.is_empty());
        assert_eq!(d.stiffening.speeds_rad_s.len(), 31);
        assert_eq!(d.stiffening.speeds_rad_s[30], 150.0);
        let exact = exact_spectrum(&arm, boundary, Centrifugal::Stiffening, 4).unwrap();
        assert_eq!(d.exact_at_rest_hz, exact.frequencies_hz);
        for k in 0..4 {
            let stiff: Vec<f64> = d.stiffening.frequencies_hz[k]
                .iter()
                .map(|f| f.unwrap())
                .collect();
            let soft: Vec<f64> = d.softening.frequencies_hz[k]
                .iter()
                .map(|f| f.unwrap())
                .collect();
            let rel = (stiff[0] - exact.frequencies_hz[k]).abs() / exact.frequencies_hz[k];
            assert!(rel < FEM_VS_EXACT_20_ELEMENTS, "{boundary} mode {k}: {rel}");
            assert_eq!(stiff[0], soft[0]);
            for i in 1..stiff.len() {
                assert!(
                    stiff[i] >= stiff[i - 1] * (1.0 - ROUNDING_SLACK),
                    "{boundary} mode {k}"
                );
                assert!(
                    soft[i] <= stiff[i] * (1.0 + ROUNDING_SLACK),
                    "{boundary} mode {k}"
                );
            }
            // Softening is visible: at 150 rad/s it lowers every mode (a real difference
            // between the two curves, not a redraw of one).
            assert!(soft[30] < stiff[30] * (1.0 - 1e-4), "{boundary} mode {k}");
        }
    }
}

#[test]
fn an_unstable_range_is_shaded_edged_and_labelled() {
    // A diagram whose softening curve loses mode 1 at 60 rad/s: the figure must show it.
    let speeds: Vec<f64> = (0..=10).map(|i| f64::from(i) * 10.0).collect();
    let stiff = CampbellCurves {
        centrifugal: Centrifugal::Stiffening,
        speeds_rad_s: speeds.clone(),
        frequencies_hz: vec![speeds.iter().map(|w| Some(10.0 + 0.1 * w)).collect()],
        unstable: vec![],
    };
    let soft = CampbellCurves {
        centrifugal: Centrifugal::StiffeningSoftening,
        speeds_rad_s: speeds.clone(),
        frequencies_hz: vec![
            speeds
                .iter()
                .map(|&w| (w < 60.0).then(|| 10.0 * (1.0 - w / 60.0)))
                .collect(),
        ],
        unstable: vec![SpeedRange {
            from_rad_s: 60.0,
            to_rad_s: 100.0,
        }],
    };
    let diagram = CampbellDiagram {
        boundary: Boundary::LockedHub,
        elements: 8,
        max_speed_rad_s: 100.0,
        stiffening: stiff,
        softening: soft,
        exact_at_rest_hz: vec![10.0],
    };
    assert_eq!(diagram.softening.onset_rad_s(), Some(60.0));
    let dir = Scratch::new("unstable");
    let out = dir.file("unstable.svg");
    campbell(&diagram, &PlotFile::new(&out, "--out", 900, 600).unwrap()).unwrap();
    let svg = Svg::load(&out, 900, 600);
    assert!(
        svg.has_text(
            "stiffening+softening: unstable (divergence) for Ω in 60.0000 to 100.0000 rad/s"
        ),
        "{:?}",
        svg.texts()
    );
    assert!(!svg.has_text("both models stable"));
    let red = hex(UNSTABLE_COLOUR);
    let doc = svg.doc();
    let shade: Vec<_> = doc
        .descendants()
        .filter(|n| n.has_tag_name("rect") && n.attribute("fill") == Some(red.as_str()))
        .collect();
    assert_eq!(shade.len(), 1, "one shaded range");
    let x: f64 = shade[0].attribute("x").unwrap().parse().unwrap();
    let w: f64 = shade[0].attribute("width").unwrap().parse().unwrap();
    // The mode curve (solid, 11 points) spans the plot: Ω = 0 at its first x, 100 at its last.
    let line = &svg.curves(&hex(SERIES_COLOURS[0]), 11)[0];
    let (x0, x1) = (line[0].0, line[10].0);
    let onset_px = x0 + 0.6 * (x1 - x0);
    assert!(
        (x - onset_px).abs() <= 1.0,
        "shade starts at {x}, onset at {onset_px}"
    );
    assert!(
        (x + w - x1).abs() <= 1.0,
        "shade ends at {}, plot at {x1}",
        x + w
    );
    // The onset edge: a vertical red line at the onset.
    let edge = svg
        .polylines()
        .into_iter()
        .filter(|(c, p)| *c == red && p.len() == 2 && p[0].0 == p[1].0)
        .count();
    assert_eq!(edge, 1);
}

#[test]
fn mode_shapes_svg_has_one_curve_per_mode_with_its_frequency_in_the_legend() {
    let dir = Scratch::new("modes_svg");
    let out = dir.file("modes.svg");
    ok(&[
        "modes",
        "--out",
        out.to_str().unwrap(),
        "--modes",
        "5",
        "--boundary",
        "locked-motor",
        "--size",
        "700x500",
    ]);
    let svg = Svg::load(&out, 700, 500);
    let arm = Config::load(None, &[]).unwrap().arm;
    let modes = exact_modes(&arm, Boundary::LockedMotor, 5).unwrap();
    for (k, mode) in modes.iter().enumerate() {
        let curves = svg.curves(&hex(SERIES_COLOURS[k]), SHAPE_SAMPLES);
        assert_eq!(curves.len(), 1, "mode {}", k + 1);
        assert_eq!(curves[0].len(), SHAPE_SAMPLES);
        let label = format!("mode {}: {:.4} Hz", k + 1, mode.frequency_hz());
        assert!(svg.has_text(&label), "missing `{label}`: {:?}", svg.texts());
    }
    assert!(svg.curves(&hex(SERIES_COLOURS[5]), 2).is_empty());
    assert!(svg.has_text("arc length s [m]") && svg.has_text("locked-motor boundary"));
}

#[test]
fn mode_shapes_png_is_not_blank() {
    let dir = Scratch::new("modes_png");
    let out = dir.file("modes.png");
    ok(&[
        "modes",
        "--out",
        out.to_str().unwrap(),
        "--modes",
        "3",
        "--size",
        "600x400",
    ]);
    let png = Png::load(&out);
    assert_eq!((png.width, png.height), (600, 400));
    assert!(png.non_white_share() > 0.04, "{}", png.non_white_share());
    for c in &SERIES_COLOURS[..3] {
        assert!(png.count(*c) > 400, "{c:?}: {}", png.count(*c));
    }
}

#[test]
fn first_cantilever_shape_matches_the_closed_form() {
    // Locked hub, no payload: a clamped-free Euler–Bernoulli beam. Mode 1 is
    // φ(x) = cosh βx − cos βx − σ(sinh βx − sin βx), σ = (cosh βL + cos βL)/(sinh βL + sin βL),
    // βL = 1.87510407 (Blevins, Formulas for Natural Frequency and Mode Shape, 1979,
    // Table 8-1); |φ| peaks at the tip with φ(L) = 2, so the normalised shape is φ/2.
    const SHAPE_TOL: f64 = 1e-7;
    let arm = ArmParams {
        payload_mass: 0.0,
        payload_inertia: 0.0,
        ..ArmParams::default()
    };
    let shapes = ModeShapes::compute(&arm, Boundary::LockedHub, 3).unwrap();
    let l = arm.link_length;
    let bl = 1.875_104_068_711_961_f64;
    let sigma = (bl.cosh() + bl.cos()) / (bl.sinh() + bl.sin());
    let m1 = &shapes.modes[0];
    assert_eq!(m1.arc_length_m.len(), SHAPE_SAMPLES);
    assert_eq!(m1.arc_length_m[SHAPE_SAMPLES - 1], l);
    for (&s, &w) in m1.arc_length_m.iter().zip(&m1.deflection) {
        let b = bl * s / l;
        let phi = b.cosh() - b.cos() - sigma * (b.sinh() - b.sin());
        assert!(
            (w - phi / 2.0).abs() < SHAPE_TOL,
            "s = {s}: {w} vs {}",
            phi / 2.0
        );
    }
    for m in &shapes.modes {
        let peak = m.deflection.iter().fold(0.0_f64, |p, v| p.max(v.abs()));
        assert!((peak - 1.0).abs() < 1e-15, "max |w| = {peak}");
        // Clamped root: w(0) = C1 + C3 = 0 up to the rounding of the null vector.
        assert!(m.deflection[0].abs() < 1e-12, "w(0) = {}", m.deflection[0]);
        assert!(m.deflection[SHAPE_SAMPLES - 1] > 0.0);
    }
    assert!(ModeShapes::compute(&arm, Boundary::LockedHub, 11).is_err());
}

#[test]
fn time_history_has_three_stacked_panels() {
    let n = 500;
    let t: Vec<f64> = (0..n).map(|i| i as f64 * 0.01).collect();
    let theta: Vec<f64> = t.iter().map(|t| 1.0 - (-t).exp()).collect();
    let tip: Vec<f64> = t
        .iter()
        .map(|t| 2e-3 * (-0.5 * t).exp() * (30.0 * t).sin())
        .collect();
    let tau: Vec<f64> = t
        .iter()
        .map(|t| if *t < 1.0 { 0.5 } else { -0.2 })
        .collect();
    let h = TimeHistory {
        time_s: &t,
        hub_angle_rad: &theta,
        tip_deflection_m: &tip,
        torque_n_m: &tau,
    };
    let dir = Scratch::new("history");
    let svg_path = dir.file("h.svg");
    time_history(&h, &PlotFile::new(&svg_path, "--plot", 900, 900).unwrap()).unwrap();
    let svg = Svg::load(&svg_path, 900, 900);
    let mut tops = Vec::new();
    for c in &SERIES_COLOURS[..3] {
        let curves = svg.curves(&hex(*c), 100);
        assert_eq!(curves.len(), 1, "{c:?}");
        // Every sample is kept (no pixel-level decimation by the backend of this figure).
        assert_eq!(curves[0].len(), n);
        tops.push(curves[0].iter().map(|p| p.1).fold(f64::INFINITY, f64::min));
    }
    // Stacked top to bottom: θ, then w(L), then τ.
    assert!(tops[0] < tops[1] && tops[1] < tops[2], "{tops:?}");
    for want in [
        "hub angle θ [rad]",
        "tip deflection w(L) [m]",
        "torque τ [N·m]",
        "time t [s]",
    ] {
        assert!(svg.has_text(want), "missing `{want}`");
    }
    let png_path = dir.file("h.png");
    time_history(&h, &PlotFile::new(&png_path, "--plot", 800, 700).unwrap()).unwrap();
    let png = Png::load(&png_path);
    assert_eq!((png.width, png.height), (800, 700));
    for c in &SERIES_COLOURS[..3] {
        assert!(png.count(*c) > 500, "{c:?}: {}", png.count(*c));
    }
    // A non-finite sample is refused with its time, not drawn.
    let mut bad = tip.clone();
    bad[7] = f64::NAN;
    let e = time_history(
        &TimeHistory {
            tip_deflection_m: &bad,
            ..h
        },
        &PlotFile::new(&png_path, "--plot", 800, 700).unwrap(),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("t = 0.07"), "{e}");
}

/// Runs a command expected to be refused: exit status 2, one line on stderr holding
/// every `needles`, and no file written.
fn refused(args: &[&str], out: &Path, needles: &[&str]) {
    let o = sff_twin(args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
    for n in needles {
        assert!(err.contains(n), "{args:?}: `{n}` not in {err}");
    }
    assert!(!out.exists(), "{args:?} wrote {}", out.display());
}

#[test]
fn bad_flags_exit_2_naming_flag_range_and_value() {
    let dir = Scratch::new("bad");
    let good = dir.file("c.svg");
    let g = good.to_str().unwrap();
    for bad in ["c.jpg", "c", "c.svg.txt"] {
        let path = dir.file(bad);
        let p = path.to_str().unwrap();
        refused(
            &["campbell", "--max-speed", "10", "--out", p],
            &path,
            &["--out", p, ".svg or .png"],
        );
        refused(&["modes", "--out", p], &path, &["--out", p, ".svg or .png"]);
    }
    for speed in ["NaN", "-5", "0", "inf", "20000"] {
        refused(
            &["campbell", "--max-speed", speed, "--out", g],
            &good,
            &["--max-speed", "> 0 and <= 10000 rad/s"],
        );
    }
    // The value itself is echoed as parsed.
    refused(
        &["campbell", "--max-speed", "NaN", "--out", g],
        &good,
        &["NaN"],
    );
    refused(
        &["campbell", "--max-speed", "-5", "--out", g],
        &good,
        &["-5"],
    );
    refused(
        &["campbell", "--max-speed", "10", "--out", g, "--points", "1"],
        &good,
        &["--points", "1", "2 to 10001"],
    );
    refused(
        &["campbell", "--max-speed", "10", "--out", g, "--modes", "0"],
        &good,
        &["--modes", "0", "1 to 10"],
    );
    refused(
        &["modes", "--out", g, "--modes", "11"],
        &good,
        &["--modes", "11", "1 to 10"],
    );
    refused(
        &["modes", "--out", g, "--size", "10x10"],
        &good,
        &["--size", "10x10", "200 to 8000"],
    );
    refused(
        &[
            "campbell",
            "--max-speed",
            "10",
            "--out",
            g,
            "--boundary",
            "loose",
        ],
        &good,
        &["loose", "free-motor, locked-motor, locked-hub, rigid-joint"],
    );
    // More modes than a one-element FEM model has (2N = 2 for the locked hub).
    refused(
        &[
            "campbell",
            "--max-speed",
            "10",
            "--out",
            g,
            "--boundary",
            "locked-hub",
            "--elements",
            "1",
            "--modes",
            "3",
        ],
        &good,
        &["modes", "3"],
    );
}

#[test]
fn simulate_plot_draws_every_sample_of_the_run() {
    use sff_twin::cli::simulate::{SimulateArgs, simulate};
    use sff_twin::profile::TorqueProfile;
    let dir = Scratch::new("simulate");
    let csv = dir.file("run.csv");
    let svg_path = dir.file("run.svg");
    let mut args = SimulateArgs {
        duration: 2.0,
        torque: Some(TorqueProfile::parse("pulse:1:0.5").unwrap()),
        speed: None,
        out: Some(csv.clone()),
        sample_rate: Some(100.0),
        sensors: false,
        json: true,
        plot: Some(dir.file("run.gif")),
    };
    let cfg = Config::default();
    let e = simulate(&cfg, &args).unwrap_err().to_string();
    assert!(
        e.contains("--plot") && e.contains("run.gif") && e.contains(".svg or .png"),
        "{e}"
    );
    assert!(
        !csv.exists(),
        "a refused --plot must stop the run before it writes"
    );

    args.plot = Some(svg_path.clone());
    simulate(&cfg, &args).unwrap();
    let (w, h) = sff_twin::plot::HistoryPlot::SIZE_PX;
    let svg = Svg::load(&svg_path, w, h);
    let rows = std::fs::read_to_string(&csv).unwrap().lines().count() - 1;
    assert_eq!(rows, 201);
    for c in &SERIES_COLOURS[..3] {
        let curves = svg.curves(&hex(*c), 100);
        assert_eq!(curves.len(), 1, "{c:?}");
        // The plot holds the CSV's samples: the same count, so the same instants.
        assert_eq!(curves[0].len(), rows);
    }
    // The torque panel shows the pulse: two levels, 1 N·m for t < 0.5 s and 0 after, so the
    // curve's pixels take two heights with the step after the first quarter of the samples
    // (sample 0 is the state before the first step, when no torque has been applied yet).
    let torque = &svg.curves(&hex(SERIES_COLOURS[2]), 100)[0];
    let high = torque[1].1;
    let low = torque[rows - 1].1;
    assert_eq!(torque[0].1, low);
    assert!(low > high + 50.0, "1 N·m above 0 N·m: {high} vs {low}");
    assert!(torque[1..].iter().all(|p| p.1 == high || p.1 == low));
    let step = 1 + torque[1..].iter().position(|p| p.1 == low).unwrap();
    assert!((50..=51).contains(&step), "step at sample {step}");
}
