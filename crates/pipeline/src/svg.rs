//! SVG drawing shared by `sweep --svg` and the HTML report: the document header, axes, text,
//! polylines, markers and legend entries, each one element per line. Coordinates are passed as
//! anything `Display` so each chart keeps its own rounding; text is XML-escaped by [`esc`].

use std::fmt::{Display, Write};

/// Line colours, one per series.
pub const COLORS: [&str; 8] = [
    "#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#8c564b", "#e377c2",
];

/// Text with `&`, `<`, `>`, `"` and `'` escaped for XML (SVG, JUnit) and HTML text and
/// attribute values; characters XML 1.0 cannot hold become U+FFFD.
pub fn esc(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            '\t' | '\n' | '\r' => out.push(c),
            c if (c as u32) < 0x20 || c == '\u{fffe}' || c == '\u{ffff}' => out.push('\u{fffd}'),
            c => out.push(c),
        }
    }
    out
}

/// Opens an SVG document of `w` x `h` pixels with a white background (`attrs` go on the `<svg>`
/// element, after its size).
pub fn open(w: impl Display, h: impl Display, attrs: &str) -> String {
    format!("<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\"{attrs} font-family=\"sans-serif\" font-size=\"11\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n")
}

/// Closes the document [`open`] began.
pub fn close(s: &mut String) {
    s.push_str("</svg>\n");
}

/// The x axis along `bottom` and the y axis along `left`, black.
pub fn axes(
    s: &mut String,
    left: impl Display + Copy,
    top: impl Display,
    right: impl Display,
    bottom: impl Display + Copy,
) {
    let _ = writeln!(s, "<line x1=\"{left}\" y1=\"{bottom}\" x2=\"{right}\" y2=\"{bottom}\" stroke=\"black\"/><line x1=\"{left}\" y1=\"{top}\" x2=\"{left}\" y2=\"{bottom}\" stroke=\"black\"/>");
}

/// A text element (`anchor`: `start`, `middle`, `end`, or None to leave it out; `attrs` go
/// before the anchor, e.g. a transform); `body` is escaped.
pub fn text(
    s: &mut String,
    x: impl Display,
    y: impl Display,
    anchor: Option<&str>,
    attrs: &str,
    body: &str,
) {
    let anchor = anchor
        .map(|a| format!(" text-anchor=\"{a}\""))
        .unwrap_or_default();
    let _ = writeln!(
        s,
        "<text x=\"{x}\" y=\"{y}\"{attrs}{anchor}>{}</text>",
        esc(body)
    );
}

/// An unfilled polyline through `points` (already formatted `x,y` pairs); `dash` is an SVG
/// dash array or `none`; `attrs` go before the points (e.g. `data-*` values).
pub fn polyline(
    s: &mut String,
    points: &[String],
    stroke: &str,
    width: f64,
    dash: &str,
    attrs: &str,
) {
    let _ = writeln!(s, "<polyline fill=\"none\" stroke=\"{stroke}\" stroke-width=\"{width}\" stroke-dasharray=\"{dash}\"{attrs} points=\"{}\"/>", points.join(" "));
}

/// A filled circle of radius `r` with a tooltip (`title`, escaped); `attrs` go after the fill.
pub fn circle(
    s: &mut String,
    cx: impl Display,
    cy: impl Display,
    r: f64,
    fill: &str,
    attrs: &str,
    title: &str,
) {
    let _ = writeln!(
        s,
        "<circle cx=\"{cx}\" cy=\"{cy}\" r=\"{r}\" fill=\"{fill}\"{attrs}><title>{}</title></circle>",
        esc(title)
    );
}

/// A line segment; `attrs` carry the stroke and anything else.
pub fn line(
    s: &mut String,
    x1: impl Display,
    y1: impl Display,
    x2: impl Display,
    y2: impl Display,
    attrs: &str,
) {
    let _ = writeln!(
        s,
        "<line x1=\"{x1}\" y1=\"{y1}\" x2=\"{x2}\" y2=\"{y2}\"{attrs}/>"
    );
}

/// A legend entry at (`x`, `y`): a 20-pixel sample of the line style, then the label.
pub fn legend(s: &mut String, x: f64, y: f64, stroke: &str, dash: &str, label: &str) {
    let _ = writeln!(s, "<line x1=\"{}\" y1=\"{:.1}\" x2=\"{}\" y2=\"{:.1}\" stroke=\"{stroke}\" stroke-width=\"2\" stroke-dasharray=\"{dash}\"/><text x=\"{}\" y=\"{:.1}\">{}</text>", x, y + 5.0, x + 20.0, y + 5.0, x + 25.0, y + 9.0, esc(label));
}

/// A linear map from data values `[lo, hi]` to pixels `[from, to]` (`to` may be below `from`,
/// as a y axis is); an empty range maps everything to the middle.
#[derive(Clone, Copy, Debug)]
pub struct Scale {
    /// Smallest data value.
    pub lo: f64,
    /// Largest data value.
    pub hi: f64,
    /// Pixel of `lo`.
    pub from: f64,
    /// Pixel of `hi`.
    pub to: f64,
}

impl Scale {
    /// The pixel of a data value.
    pub fn at(&self, v: f64) -> f64 {
        if self.hi > self.lo {
            self.from + (self.to - self.from) * (v - self.lo) / (self.hi - self.lo)
        } else {
            (self.from + self.to) / 2.0
        }
    }
}

/// About `n` round tick values (1, 2 or 5 times a power of ten apart) covering `[lo, hi]`.
pub fn ticks(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    if hi <= lo || !lo.is_finite() || !hi.is_finite() || n == 0 {
        return vec![lo];
    }
    let raw = (hi - lo) / n as f64;
    let p = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|k| k * p)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * p);
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    (first..=last).map(|k| k as f64 * step).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escaping_keeps_markup_out() {
        assert_eq!(
            esc("a<b & \"c\"\u{1}"),
            "a&lt;b &amp; &quot;c&quot;\u{fffd}"
        );
    }

    #[test]
    fn ticks_are_round_and_inside() {
        assert_eq!(ticks(0.0, 10.0, 5), vec![0.0, 2.0, 4.0, 6.0, 8.0, 10.0]);
        let t = ticks(-0.37, 1.21, 4);
        assert_eq!(t, vec![0.0, 0.5, 1.0]);
        assert_eq!(ticks(3.0, 3.0, 4), vec![3.0]);
    }

    #[test]
    fn scales_map_ends_to_ends() {
        let y = Scale {
            lo: 0.0,
            hi: 2.0,
            from: 100.0,
            to: 10.0,
        };
        assert_eq!((y.at(0.0), y.at(2.0), y.at(1.0)), (100.0, 10.0, 55.0));
    }
}
