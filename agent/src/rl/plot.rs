//! Line charts as hand-written SVG: training curves, optionally with a shaded band
//! (mean ± standard deviation over seeds).

use std::fmt::Write;

/// One line of a chart.
pub struct Series {
    /// The legend's label.
    pub name: String,
    /// (x, y) in drawing order.
    pub points: Vec<(f64, f64)>,
    /// Optional (x, low, high) band around the line.
    pub band: Vec<(f64, f64, f64)>,
}

const COLORS: [&str; 8] = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf"];

fn esc(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

/// A chart of `series`, 720 x 420 pixels. `y_range` fixes the y axis when given.
pub fn line_chart(title: &str, x_label: &str, y_label: &str, series: &[Series], y_range: Option<(f64, f64)>) -> String {
    let (w, h) = (720.0, 420.0);
    let (l, r, t, b) = (70.0, 180.0, 40.0, 50.0);
    let all = series.iter().flat_map(|s| s.points.iter().copied().chain(s.band.iter().flat_map(|&(x, lo, hi)| [(x, lo), (x, hi)])));
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for (x, y) in all {
        if x.is_finite() && y.is_finite() {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
    }
    if x0 > x1 {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    if let Some((a, b)) = y_range {
        (y0, y1) = (a, b);
    }
    if (x1 - x0).abs() < 1e-12 {
        x1 = x0 + 1.0;
    }
    if (y1 - y0).abs() < 1e-12 {
        y1 = y0 + 1.0;
    }
    let px = |x: f64| l + (x - x0) / (x1 - x0) * (w - l - r);
    let py = |y: f64| h - b - (y.clamp(y0, y1) - y0) / (y1 - y0) * (h - t - b);
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="sans-serif" font-size="12">"#
    );
    let _ = writeln!(s, r#"<rect width="{w}" height="{h}" fill="white"/>"#);
    let _ = writeln!(s, r#"<text x="{}" y="22" text-anchor="middle" font-size="14">{}</text>"#, (w - r + l) / 2.0, esc(title));
    for i in 0..=5 {
        let fy = y0 + (y1 - y0) * i as f64 / 5.0;
        let fx = x0 + (x1 - x0) * i as f64 / 5.0;
        let _ = writeln!(s, r##"<line x1="{l}" x2="{}" y1="{:.1}" y2="{:.1}" stroke="#ddd"/>"##, w - r, py(fy), py(fy));
        let _ = writeln!(s, r#"<text x="{}" y="{:.1}" text-anchor="end">{}</text>"#, l - 6.0, py(fy) + 4.0, tick(fy));
        let _ = writeln!(s, r#"<text x="{:.1}" y="{}" text-anchor="middle">{}</text>"#, px(fx), h - b + 16.0, tick(fx));
    }
    let _ = writeln!(s, r#"<rect x="{l}" y="{t}" width="{}" height="{}" fill="none" stroke="black"/>"#, w - l - r, h - t - b);
    let _ = writeln!(s, r#"<text x="{}" y="{}" text-anchor="middle">{}</text>"#, (w - r + l) / 2.0, h - 12.0, esc(x_label));
    let _ = writeln!(
        s,
        r#"<text x="16" y="{}" text-anchor="middle" transform="rotate(-90 16 {})">{}</text>"#,
        (h - b + t) / 2.0,
        (h - b + t) / 2.0,
        esc(y_label)
    );
    for (i, se) in series.iter().enumerate() {
        let c = COLORS[i % COLORS.len()];
        if !se.band.is_empty() {
            let mut d = String::new();
            for (j, &(x, _, hi)) in se.band.iter().enumerate() {
                let _ = write!(d, "{}{:.1},{:.1} ", if j == 0 { "M" } else { "L" }, px(x), py(hi));
            }
            for &(x, lo, _) in se.band.iter().rev() {
                let _ = write!(d, "L{:.1},{:.1} ", px(x), py(lo));
            }
            let _ = writeln!(s, r#"<path d="{d}Z" fill="{c}" fill-opacity="0.18" stroke="none"/>"#);
        }
        let pts: Vec<String> = se.points.iter().filter(|p| p.1.is_finite()).map(|&(x, y)| format!("{:.1},{:.1}", px(x), py(y))).collect();
        let _ = writeln!(s, r#"<polyline points="{}" fill="none" stroke="{c}" stroke-width="2"/>"#, pts.join(" "));
        let ly = t + 14.0 + 18.0 * i as f64;
        let _ = writeln!(s, r#"<line x1="{}" x2="{}" y1="{ly}" y2="{ly}" stroke="{c}" stroke-width="3"/>"#, w - r + 10.0, w - r + 30.0);
        let _ = writeln!(s, r#"<text x="{}" y="{}">{}</text>"#, w - r + 36.0, ly + 4.0, esc(&se.name));
    }
    s.push_str("</svg>\n");
    s
}

fn tick(v: f64) -> String {
    let a = v.abs();
    if a >= 1e6 {
        format!("{:.1}M", v / 1e6)
    } else if a >= 1e3 {
        format!("{:.0}k", v / 1e3)
    } else if a >= 10.0 {
        format!("{v:.0}")
    } else {
        format!("{v:.2}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chart_has_one_polyline_per_series_and_escapes_names() {
        let s = vec![
            Series { name: "a<b".into(), points: vec![(0.0, 0.5), (10.0, 0.9)], band: vec![(0.0, 0.4, 0.6), (10.0, 0.8, 1.0)] },
            Series { name: "c".into(), points: vec![(0.0, 0.1), (10.0, 0.2)], band: vec![] },
        ];
        let svg = line_chart("t", "episodes", "accuracy", &s, Some((0.0, 1.0)));
        assert_eq!(svg.matches("<polyline").count(), 2);
        assert_eq!(svg.matches("<path").count(), 1);
        assert!(svg.contains("a&lt;b"));
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
    }
}

/// (episodes, val_accuracy, val_moves) rows of a `metrics.csv` written by `roep train`.
pub fn read_curve(csv: &str) -> Result<Vec<(f64, f64, f64)>, String> {
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().ok_or("empty metrics.csv")?.split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).ok_or(format!("metrics.csv has no `{name}` column"));
    let (e, a, m) = (col("episodes")?, col("val_accuracy")?, col("val_moves")?);
    lines
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let num = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).ok_or(format!("bad metrics.csv row `{l}`"));
            Ok((num(e)?, num(a)?, num(m)?))
        })
        .collect()
}

/// Mean and standard deviation over runs, row by row (runs of one config log at the same
/// episodes); the band is mean ± sd.
pub fn mean_sd(name: &str, runs: &[Vec<(f64, f64)>]) -> Series {
    let n = runs.iter().map(|r| r.len()).min().unwrap_or(0);
    let mut points = Vec::with_capacity(n);
    let mut band = Vec::with_capacity(n);
    for i in 0..n {
        let x = runs[0][i].0;
        let ys: Vec<f64> = runs.iter().map(|r| r[i].1).collect();
        let mean = ys.iter().sum::<f64>() / ys.len() as f64;
        let sd = (ys.iter().map(|y| (y - mean).powi(2)).sum::<f64>() / ys.len() as f64).sqrt();
        points.push((x, mean));
        band.push((x, mean - sd, mean + sd));
    }
    Series { name: name.to_string(), points, band }
}

#[cfg(test)]
mod curve_tests {
    use super::*;

    #[test]
    fn curves_parse_and_average() {
        let csv = "episodes,stage,val_accuracy,val_moves\n0,L1,0.5,6\n100,L1,0.9,1.5\n";
        let c = read_curve(csv).unwrap();
        assert_eq!(c, vec![(0.0, 0.5, 6.0), (100.0, 0.9, 1.5)]);
        assert!(read_curve("episodes\n1\n").is_err());
        let s = mean_sd("x", &[vec![(0.0, 1.0), (1.0, 2.0)], vec![(0.0, 3.0), (1.0, 2.0), (2.0, 9.0)]]);
        assert_eq!(s.points, vec![(0.0, 2.0), (1.0, 2.0)]);
        assert_eq!(s.band[0], (0.0, 1.0, 3.0));
        assert_eq!(s.band[1], (1.0, 2.0, 2.0));
    }
}
