//! The report page: one folder a reviewer opens in a browser. Static HTML
//! with relative links only (no script, nothing fetched from anywhere), so
//! it works from a file system, a web server or an archive alike.

use super::chart::{short, ChartFrame};
use crate::picture::escape as esc;

/// One row of the per-frame table.
#[derive(Clone, Debug)]
pub struct Row {
    pub chart: ChartFrame,
    pub left_prims: Vec<String>,
    pub right_prims: Vec<String>,
    pub left_d_min: Option<f64>,
    pub right_d_min: Option<f64>,
}

/// A violating frame's before/after anaglyph thumbnails (paths relative to
/// the report folder).
#[derive(Clone, Debug)]
pub struct Thumbs {
    pub frame: f64,
    pub before: String,
    pub after: String,
    pub width: u32,
    pub height: u32,
    pub sides: String,
}

/// A chart beside the depth chart (the rig solve's), as SVG with a PNG.
#[derive(Clone, Debug)]
pub struct Figure {
    pub heading: String,
    pub svg: String,
    pub png: String,
    pub caption: String,
}

pub struct Page {
    pub title: String,
    pub stage: String,
    pub camera: String,
    pub facts: Vec<(String, String)>,
    pub chart_svg: String,
    pub chart_png: String,
    pub figures: Vec<Figure>,
    pub rows: Vec<Row>,
    pub thumbs: Vec<Thumbs>,
    pub files: Vec<(String, String)>,
    pub render_width: u32,
    pub units: String,
}

fn depth(v: Option<f64>) -> String {
    v.map(short).unwrap_or_else(|| "–".into())
}

const STYLE: &str = r#"
body { font-family: "DejaVu Sans", Helvetica, Arial, sans-serif; margin: 24px 32px; color: #222; background: #fafafa; }
h1 { font-size: 22px; margin-bottom: 4px; } h2 { font-size: 18px; margin-top: 32px; }
.meta { color: #555; margin: 2px 0 16px; }
dl.facts { display: grid; grid-template-columns: max-content auto; gap: 2px 16px; font-size: 14px; }
dl.facts dt { color: #666; } dl.facts dd { margin: 0; }
img.chart { max-width: 100%; height: auto; background: #fff; border: 1px solid #ddd; }
table { border-collapse: collapse; font-size: 12px; background: #fff; }
th, td { border: 1px solid #ddd; padding: 3px 6px; text-align: right; vertical-align: top; }
th { background: #eee; position: sticky; top: 0; }
td.prims { text-align: left; font-family: monospace; max-width: 340px; }
tr.violates td { background: #fde8e8; }
.pair { display: inline-block; margin: 0 24px 24px 0; vertical-align: top; }
.pair figure { display: inline-block; margin: 0 8px 0 0; }
.pair figcaption { font-size: 12px; color: #444; }
.pair img { border: 1px solid #ccc; }
ul.files { font-size: 14px; }
"#;

/// The page's HTML.
pub fn html(p: &Page) -> String {
    let mut h = String::new();
    h.push_str("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n");
    h.push_str("<link rel=\"icon\" href=\"data:,\">\n");
    h.push_str(&format!("<title>{}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n", esc(&p.title)));
    h.push_str(&format!("<h1>{}</h1>\n<p class=\"meta\">{} &middot; camera <code>{}</code></p>\n", esc(&p.title), esc(&p.stage), esc(&p.camera)));
    h.push_str("<dl class=\"facts\">\n");
    for (k, v) in &p.facts {
        h.push_str(&format!("<dt>{}</dt><dd>{}</dd>\n", esc(k), esc(v)));
    }
    h.push_str("</dl>\n");

    h.push_str("<h2 id=\"chart\">Depth chart</h2>\n");
    h.push_str(&format!(
        "<p><a href=\"{svg}\"><img class=\"chart\" src=\"{svg}\" width=\"1200\" height=\"860\" alt=\"depth chart\"></a><br><small>Also as <a href=\"{png}\">PNG</a>.</small></p>\n",
        svg = esc(&p.chart_svg),
        png = esc(&p.chart_png)
    ));
    for f in &p.figures {
        h.push_str(&format!(
            "<h2>{}</h2>\n<p><a href=\"{svg}\"><img class=\"chart\" src=\"{svg}\" width=\"1200\" height=\"800\" alt=\"{alt}\"></a><br><small>{caption} Also as <a href=\"{png}\">PNG</a>.</small></p>\n",
            esc(&f.heading),
            svg = esc(&f.svg),
            png = esc(&f.png),
            alt = esc(&f.heading),
            caption = esc(&f.caption)
        ));
    }

    h.push_str("<h2 id=\"violations\">Violating frames, before and after the masks</h2>\n");
    if p.thumbs.is_empty() {
        h.push_str("<p>No frame violates: the shot needs no floating window.</p>\n");
    }
    for t in &p.thumbs {
        let f = crate::scene::fmt_frame(t.frame);
        h.push_str(&format!("<div class=\"pair\" id=\"frame-{f}\"><div><b>Frame {f}</b> ({})</div>\n", esc(&t.sides)));
        for (label, src) in [("before", &t.before), ("after", &t.after)] {
            h.push_str(&format!(
                "<figure><img src=\"{}\" width=\"{}\" height=\"{}\" alt=\"frame {f} {label}\"><figcaption>{label} (red-cyan anaglyph)</figcaption></figure>\n",
                esc(src),
                t.width,
                t.height
            ));
        }
        h.push_str("</div>\n");
    }

    h.push_str(&format!(
        "<h2 id=\"table\">Per frame</h2>\n<p>Depths in {}; parallax in % of the screen width and in pixels at {} px wide (negative: in front of the screen).</p>\n",
        esc(&p.units),
        p.render_width
    ));
    h.push_str("<table>\n<thead><tr><th>frame</th><th>convergence</th><th>z_MPP</th><th>nearest</th><th>parallax</th><th>farthest</th><th>parallax</th><th>left d_min</th><th>left mask</th><th>mask parallax</th><th>right d_min</th><th>right mask</th><th>mask parallax</th><th>left violating prims</th><th>right violating prims</th></tr></thead>\n<tbody>\n");
    let par = |c: &ChartFrame, z: Option<f64>| match z {
        Some(z) => {
            let pct = c.parallax_pct(z);
            format!("{}% / {} px", short(pct), short(pct / 100.0 * p.render_width as f64))
        }
        None => "–".into(),
    };
    for r in &p.rows {
        let c = &r.chart;
        let f = crate::scene::fmt_frame(c.frame);
        let class = if c.violates() { " class=\"violates\"" } else { "" };
        let frame_cell = if c.violates() { format!("<a href=\"#frame-{f}\">{f}</a>") } else { f.clone() };
        h.push_str(&format!(
            "<tr{class}><td>{frame_cell}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td class=\"prims\">{}</td><td class=\"prims\">{}</td></tr>\n",
            short(c.convergence),
            short(c.z_mpp),
            depth(c.nearest),
            par(c, c.nearest),
            depth(c.farthest),
            par(c, c.farthest),
            depth(r.left_d_min),
            depth(c.left_mask),
            par(c, c.left_mask),
            depth(r.right_d_min),
            depth(c.right_mask),
            par(c, c.right_mask),
            r.left_prims.iter().map(|s| esc(s)).collect::<Vec<_>>().join("<br>"),
            r.right_prims.iter().map(|s| esc(s)).collect::<Vec<_>>().join("<br>"),
        ));
    }
    h.push_str("</tbody>\n</table>\n");

    h.push_str("<h2 id=\"files\">Files</h2>\n<ul class=\"files\">\n");
    for (href, what) in &p.files {
        h.push_str(&format!("<li><a href=\"{}\">{}</a>: {}</li>\n", esc(href), esc(href), esc(what)));
    }
    h.push_str("</ul>\n</body>\n</html>\n");
    h
}
