//! Where a figure goes: the file, its format (chosen by the extension) and its size, and the
//! one routine that renders a [`Figure`] to SVG or PNG.
//!
//! SVG is written by plotters' SVG backend (text stays text, in the viewer's sans-serif
//! font). PNG is rasterised by plotters' bitmap backend into an RGB buffer and encoded with
//! the `png` crate; its text is drawn with DejaVu Sans, embedded in the binary (licence in
//! `assets/fonts/LICENSE-DejaVu.txt`), so no system font library or font file is needed at
//! run time.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::{
    BLACK, BitMapBackend, Circle, Color, DrawingArea, DrawingAreaErrorKind, DrawingBackend,
    IntoDrawingArea, IntoFont, IntoTextStyle, PathElement, RGBColor, Rectangle, SVGBackend, Text,
    WHITE,
};
use plotters::style::FontStyle;
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// DejaVu Sans 2.37, the font every figure's text is laid out and (in PNG) drawn with.
static DEJAVU_SANS: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");

/// The font family name figures ask for; [`render`] registers [`DEJAVU_SANS`] under it.
pub(crate) const FONT: &str = "sans-serif";

/// Smallest accepted figure width or height, in pixels.
pub const MIN_SIZE_PX: u32 = 200;
/// Largest accepted figure width or height, in pixels.
pub const MAX_SIZE_PX: u32 = 8000;

/// Image file format, chosen by the file name's extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImageFormat {
    /// Scalable vector graphics (`.svg`).
    Svg,
    /// Portable network graphics, 8-bit RGB (`.png`).
    Png,
}

impl ImageFormat {
    /// The format of `path` by its extension (`.svg` or `.png`, any letter case).
    ///
    /// # Errors
    /// [`crate::Error::Usage`] naming `flag`, what is allowed and the path given, for any
    /// other extension or none.
    pub fn from_path(path: &Path, flag: &str) -> crate::Result<Self> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        match ext.as_deref() {
            Some("svg") => Ok(ImageFormat::Svg),
            Some("png") => Ok(ImageFormat::Png),
            _ => Err(crate::Error::Usage(format!(
                "invalid {flag} `{}`: allowed a file name ending in .svg or .png",
                path.display()
            ))),
        }
    }
}

/// A figure's destination: file, format and size in pixels.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PlotFile {
    /// The file written (created or replaced).
    pub path: PathBuf,
    /// Its format, from the extension.
    pub format: ImageFormat,
    /// Width in pixels (SVG: user units).
    pub width_px: u32,
    /// Height in pixels (SVG: user units).
    pub height_px: u32,
}

impl PlotFile {
    /// A destination at `path` of `width_px` × `height_px`; `flag` names the command-line
    /// flag `path` came from, for the error message.
    ///
    /// # Errors
    /// [`crate::Error::Usage`] for an extension other than `.svg` / `.png`, or a side
    /// outside [`MIN_SIZE_PX`]`..=`[`MAX_SIZE_PX`].
    pub fn new(path: &Path, flag: &str, width_px: u32, height_px: u32) -> crate::Result<Self> {
        let format = ImageFormat::from_path(path, flag)?;
        for (name, v) in [("width", width_px), ("height", height_px)] {
            if !(MIN_SIZE_PX..=MAX_SIZE_PX).contains(&v) {
                return Err(crate::Error::Usage(format!(
                    "invalid figure {name} {v} px: allowed {MIN_SIZE_PX} to {MAX_SIZE_PX}"
                )));
            }
        }
        Ok(Self {
            path: path.to_path_buf(),
            format,
            width_px,
            height_px,
        })
    }
}

/// Parses a figure size `WIDTHxHEIGHT` in pixels (e.g. `1024x768`).
///
/// # Errors
/// [`crate::Error::Usage`] naming `flag`, the allowed form and range and the text given.
pub fn parse_size(text: &str, flag: &str) -> crate::Result<(u32, u32)> {
    let bad = || {
        crate::Error::Usage(format!(
            "invalid {flag} `{text}`: allowed WIDTHxHEIGHT in pixels, each {MIN_SIZE_PX} to {MAX_SIZE_PX}"
        ))
    };
    let (w, h) = text.split_once(['x', 'X']).ok_or_else(bad)?;
    let side = |s: &str| {
        s.trim()
            .parse::<u32>()
            .ok()
            .filter(|v| (MIN_SIZE_PX..=MAX_SIZE_PX).contains(v))
    };
    match (side(w), side(h)) {
        (Some(w), Some(h)) => Ok((w, h)),
        _ => Err(bad()),
    }
}

/// Something that can draw itself on any plotters drawing area.
pub(crate) trait Figure {
    /// Draws the whole figure on `root` (already filled with the background).
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>>;
}

/// Caption font size in pixels.
const CAPTION_PX: u32 = 22;
/// Font size of the notes under a caption, in pixels.
const NOTE_PX: u32 = 15;

/// Height in pixels of a title block holding a caption and `notes` lines under it.
pub(crate) fn title_height(notes: usize) -> u32 {
    12 + (CAPTION_PX + 8) + notes as u32 * (NOTE_PX + 6)
}

/// Draws a centred `caption` and, under it, one centred line per note in `colour`, on
/// `area` (sized by [`title_height`]).
pub(crate) fn title<DB: DrawingBackend>(
    area: DrawingArea<DB, Shift>,
    caption: &str,
    notes: &[String],
    colour: RGBColor,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let centre = area.dim_in_pixel().0 as i32 / 2;
    let top = Pos::new(HPos::Center, VPos::Top);
    area.draw(&Text::new(
        caption.to_string(),
        (centre, 12),
        (FONT, CAPTION_PX).into_font().color(&BLACK).pos(top),
    ))?;
    let mut y = 12 + (CAPTION_PX + 8) as i32;
    for note in notes {
        area.draw(&Text::new(
            note.clone(),
            (centre, y),
            (FONT, NOTE_PX).into_font().color(&colour).pos(top),
        ))?;
        y += (NOTE_PX + 6) as i32;
    }
    Ok(())
}

/// How a legend entry shows its series.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Swatch {
    /// A solid line of this colour, 2 px.
    Line(RGBColor),
    /// A thin solid line of this colour, 1 px.
    ThinLine(RGBColor),
    /// A dashed line of this colour, 2 px.
    Dashed(RGBColor),
    /// A filled block of this colour (a series' colour, whatever its line style).
    Block(RGBColor),
    /// A hollow circle marker of this colour.
    Circle(RGBColor),
}

/// Legend font size in pixels.
const LEGEND_PX: u32 = 15;
/// Height of one legend row in pixels.
const LEGEND_ROW_PX: i32 = 24;
/// Swatch width in pixels.
const SWATCH_PX: i32 = 28;

/// Width in pixels of a legend column for `labels`, at most `max_px`.
pub(crate) fn legend_width<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    labels: &[&str],
    max_px: u32,
) -> u32 {
    let font = (FONT, LEGEND_PX).into_text_style(area);
    let text = labels
        .iter()
        .map(|l| area.estimate_text_size(l, &font).map(|s| s.0).unwrap_or(0))
        .max()
        .unwrap_or(0);
    (text + SWATCH_PX as u32 + 40).min(max_px)
}

/// Draws a legend, one row per entry, at the top of `area` (a column beside the chart, so
/// that it never covers a curve), starting `top_px` down.
pub(crate) fn legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    entries: &[(Swatch, String)],
    top_px: i32,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let x0 = 12;
    let left = Pos::new(HPos::Left, VPos::Center);
    for (i, (swatch, label)) in entries.iter().enumerate() {
        let y = top_px + LEGEND_ROW_PX / 2 + i as i32 * LEGEND_ROW_PX;
        let (a, b) = ((x0, y), (x0 + SWATCH_PX, y));
        match *swatch {
            Swatch::Line(c) => area.draw(&PathElement::new(vec![a, b], c.stroke_width(2)))?,
            Swatch::ThinLine(c) => area.draw(&PathElement::new(vec![a, b], c.stroke_width(1)))?,
            Swatch::Dashed(c) => {
                area.draw(&DashedPathElement::new(vec![a, b], 7, 4, c.stroke_width(2)))?
            }
            Swatch::Block(c) => area.draw(&Rectangle::new(
                [(x0, y - 5), (x0 + SWATCH_PX, y + 5)],
                c.filled(),
            ))?,
            Swatch::Circle(c) => {
                area.draw(&Circle::new((x0 + SWATCH_PX / 2, y), 5, c.stroke_width(2)))?
            }
        }
        area.draw(&Text::new(
            label.clone(),
            (x0 + SWATCH_PX + 10, y),
            (FONT, LEGEND_PX).into_font().color(&BLACK).pos(left),
        ))?;
    }
    Ok(())
}

/// A tick label: `v` to six significant digits, without trailing zeros, and no `-0`.
pub(crate) fn tick(v: &f64) -> String {
    let v = *v;
    if v == 0.0 || !v.is_finite() {
        return if v.is_finite() {
            "0".into()
        } else {
            v.to_string()
        };
    }
    let digits = (5 - v.abs().log10().floor() as i64).clamp(0, 12) as usize;
    let text = format!("{v:.digits$}");
    let text = if text.contains('.') {
        text.trim_end_matches('0').trim_end_matches('.')
    } else {
        text.as_str()
    };
    if text == "-0" {
        "0".into()
    } else {
        text.to_string()
    }
}

/// Registers the embedded font once per process.
fn register_font() -> crate::Result<()> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font(FONT, FontStyle::Normal, DEJAVU_SANS).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(io_error(
            Path::new("assets/fonts/DejaVuSans.ttf"),
            "the embedded font could not be parsed",
        ))
    }
}

fn io_error(path: &Path, e: impl std::fmt::Display) -> crate::Error {
    crate::Error::Io {
        path: path.to_path_buf(),
        source: std::io::Error::other(e.to_string()),
    }
}

/// Draws `figure` on a white background and writes it to `out`.
///
/// # Errors
/// [`crate::Error::Io`] naming the file if drawing, encoding or writing fails.
pub(crate) fn render<F: Figure>(figure: &F, out: &PlotFile) -> crate::Result<()> {
    register_font()?;
    let size = (out.width_px, out.height_px);
    let path = out.path.as_path();
    let bytes = match out.format {
        ImageFormat::Svg => {
            let mut text = String::new();
            {
                let root = SVGBackend::with_string(&mut text, size).into_drawing_area();
                root.fill(&WHITE).map_err(|e| io_error(path, e))?;
                figure.draw(&root).map_err(|e| io_error(path, e))?;
                root.present().map_err(|e| io_error(path, e))?;
            }
            text.into_bytes()
        }
        ImageFormat::Png => {
            let mut rgb = vec![0u8; 3 * out.width_px as usize * out.height_px as usize];
            {
                let root = BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area();
                root.fill(&WHITE).map_err(|e| io_error(path, e))?;
                figure.draw(&root).map_err(|e| io_error(path, e))?;
                root.present().map_err(|e| io_error(path, e))?;
            }
            encode_png(&rgb, size).map_err(|e| io_error(path, e))?
        }
    };
    std::fs::write(path, bytes).map_err(|source| crate::Error::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Encodes an 8-bit RGB buffer of `size` as PNG.
fn encode_png(rgb: &[u8], size: (u32, u32)) -> Result<Vec<u8>, png::EncodingError> {
    let mut bytes = Vec::new();
    {
        let mut encoder = png::Encoder::new(&mut bytes, size.0, size.1);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        let mut writer = encoder.write_header()?;
        writer.write_image_data(rgb)?;
        writer.finish()?;
    }
    Ok(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn extension_picks_the_format_and_anything_else_names_the_flag() {
        assert_eq!(
            ImageFormat::from_path(Path::new("a/b.SVG"), "--out").unwrap(),
            ImageFormat::Svg
        );
        assert_eq!(
            ImageFormat::from_path(Path::new("c.png"), "--out").unwrap(),
            ImageFormat::Png
        );
        for bad in ["c.jpg", "c", "svg", "c.svg.txt"] {
            let e = ImageFormat::from_path(Path::new(bad), "--plot")
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("--plot") && e.contains(bad) && e.contains(".svg or .png"),
                "{e}"
            );
        }
    }

    #[test]
    fn size_parses_and_refuses_nonsense() {
        assert_eq!(parse_size("1024x768", "--size").unwrap(), (1024, 768));
        assert_eq!(parse_size("200X8000", "--size").unwrap(), (200, 8000));
        for bad in [
            "1024",
            "0x768",
            "199x300",
            "300x8001",
            "ax300",
            "-300x300",
            "300x300x3",
        ] {
            let e = parse_size(bad, "--size").unwrap_err().to_string();
            assert!(e.contains("--size") && e.contains(bad), "{e}");
        }
        assert!(PlotFile::new(Path::new("a.png"), "--out", 100, 300).is_err());
    }

    #[test]
    fn ticks_are_short_and_never_negative_zero() {
        for (v, want) in [
            (0.30000000000000004, "0.3"),
            (160.0, "160"),
            (-0.0, "0"),
            (-5.55e-17, "0"),
            (2.5e-4, "0.00025"),
            (-1.25, "-1.25"),
            (12345.678, "12345.7"),
        ] {
            assert_eq!(tick(&v), want, "{v}");
        }
    }

    #[test]
    fn embedded_font_parses() {
        register_font().unwrap();
    }
}
