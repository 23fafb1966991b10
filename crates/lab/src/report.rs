//! The reproduction report: an ordered list of [`Section`]s, rendered twice from the same
//! text — to Markdown (`report/README.md`, readable on a forge or in a terminal) and to one
//! self-contained HTML page (`report/index.html`, inline CSS, no script, no network).
//!
//! A section's body is CommonMark with GFM tables. Build tables with [`Table`] (so both
//! renderings get the same alignment and every cell is escaped) and compare with the
//! paper's published numbers through [`num`], [`delta`] and [`delta_pct`] (one convention
//! for the whole report: Δ = ours − paper in the quantity's unit, Δ % = (ours − paper) /
//! paper). A figure is a paragraph holding only `![caption](path.svg)`, the path relative
//! to the report folder; the page turns it into a `<figure>` with the caption under it and
//! links it to the full-size file. The page shows figures with `<img src>` rather than
//! inlining the SVGs: the report folder is the unit anyway (the raw CSV logs sit beside the
//! page), the same files serve README.md, and some figures are large (a 60 s run's
//! positions plot is about 1 MB), which would make an inlined page several MB.
//!
//! # Adding a section
//!
//! Work beyond the paper (MPC, gain tuning, …) adds its section with one push, after the
//! paper's sections and before the report is written:
//!
//! ```text
//! let mut body = String::new();
//! let mut t = Table::new(&["method", "helix 100 mm/s RMSE (mm)"], 1);
//! t.row([ "PI (paper)".into(), num(Some(pi), 2) ]);
//! t.row([ "MPC".into(), num(Some(mpc), 2) ]);
//! writeln!(body, "{t}\n![MPC on the helix](runs/mpc_helix/history.svg)\n")?;
//! report.push(Section::new("beyond-mpc", "Beyond the paper: MPC", body));
//! ```
//!
//! It then appears in README.md, in index.html and in the page's table of contents, in
//! push order; its numbers go into `summary.json` through the stage's JSON.

use std::fmt::{self, Write as _};

use pulldown_cmark::{Event, Options, Parser, Tag, TagEnd};

/// One section of the report.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Section {
    /// Anchor of the section in the page (`index.html#id`): lowercase, `a-z0-9-`.
    pub id: String,
    /// Heading, plain text.
    pub title: String,
    /// CommonMark with GFM tables; may use `###` sub-headings.
    pub body: String,
}

impl Section {
    /// A section with anchor `id`, heading `title` and Markdown `body`.
    pub fn new(id: impl Into<String>, title: impl Into<String>, body: impl Into<String>) -> Self {
        Self {
            id: id.into(),
            title: title.into(),
            body: body.into(),
        }
    }
}

/// The whole report: a title, an introduction and its sections, in order.
#[derive(Debug, Clone, Default)]
pub struct Report {
    /// Page title and top heading.
    pub title: String,
    /// Markdown shown under the title, before the table of contents.
    pub intro: String,
    /// The sections, in reading order.
    pub sections: Vec<Section>,
}

impl Report {
    /// An empty report titled `title`.
    pub fn new(title: impl Into<String>) -> Self {
        Self {
            title: title.into(),
            ..Self::default()
        }
    }

    /// Appends `section`.
    pub fn push(&mut self, section: Section) {
        self.sections.push(section);
    }

    /// `report/README.md`: `# title`, the introduction, then `## title` and the body of
    /// every section.
    pub fn to_markdown(&self) -> String {
        let mut md = format!("# {}\n\n", self.title);
        if !self.intro.is_empty() {
            md.push_str(self.intro.trim_end());
            md.push_str("\n\n");
        }
        for s in &self.sections {
            let _ = write!(md, "## {}\n\n{}\n\n", s.title, s.body.trim_end());
        }
        md.truncate(md.trim_end().len());
        md.push('\n');
        md
    }

    /// `report/index.html`: one page, inline CSS, no script, nothing fetched from the
    /// network; figures are `<img>` elements pointing at files beside the page.
    pub fn to_html(&self) -> String {
        let mut h = String::with_capacity(64 * 1024);
        let title = escape(&self.title);
        let _ = write!(
            h,
            "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
             <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n\
             <title>{title}</title>\n<style>\n{CSS}</style>\n</head>\n<body>\n<header>\n<h1>{title}</h1>\n"
        );
        h.push_str(&markdown_to_html(&self.intro));
        h.push_str("</header>\n<nav>\n<h2>Contents</h2>\n<ol>\n");
        for s in &self.sections {
            let _ = writeln!(
                h,
                "<li><a href=\"#{}\">{}</a></li>",
                escape(&s.id),
                escape(&s.title)
            );
        }
        h.push_str("</ol>\n</nav>\n<main>\n");
        for s in &self.sections {
            let _ = write!(
                h,
                "<section id=\"{}\">\n<h2>{}</h2>\n{}</section>\n",
                escape(&s.id),
                escape(&s.title),
                markdown_to_html(&s.body)
            );
        }
        h.push_str("</main>\n</body>\n</html>\n");
        h
    }
}

/// The page's style: readable on a laptop and on paper, wide tables scroll sideways.
const CSS: &str = r#"body { font: 15px/1.5 system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; color: #1b1b1b; background: #fff; max-width: 78rem; margin: 0 auto; padding: 0 1.5rem 4rem; }
header { border-bottom: 2px solid #2a5d8f; margin-bottom: 1rem; }
h1 { font-size: 1.6rem; margin: 1.2rem 0 .4rem; }
h2 { font-size: 1.3rem; margin-top: 2.2rem; border-bottom: 1px solid #ccd; padding-bottom: .2rem; }
h3 { font-size: 1.08rem; margin-top: 1.6rem; }
nav h2 { font-size: 1rem; border: 0; margin: .8rem 0 .2rem; }
nav ol { columns: 2; margin-top: 0; }
a { color: #2a5d8f; }
code { font: .9em ui-monospace, "SFMono-Regular", Menlo, Consolas, monospace; background: #f2f3f5; padding: 0 .2em; border-radius: 3px; }
pre { background: #f2f3f5; padding: .6rem .8rem; overflow-x: auto; }
pre code { background: none; padding: 0; }
table { border-collapse: collapse; margin: .8rem 0 1.2rem; display: block; overflow-x: auto; max-width: 100%; font-variant-numeric: tabular-nums; }
th, td { border: 1px solid #c9ccd3; padding: .25rem .55rem; vertical-align: top; }
th { background: #eef1f6; }
tbody tr:nth-child(even) { background: #f8f9fb; }
.figures { display: flex; flex-wrap: wrap; gap: 1rem; margin: 1rem 0; }
figure { margin: 0; flex: 1 1 26rem; max-width: 38rem; }
figure img { width: 100%; height: auto; border: 1px solid #e1e3e8; }
figcaption { font-size: .88rem; color: #444; margin-top: .2rem; }
blockquote { border-left: 4px solid #d0a000; margin-left: 0; padding: .1rem 1rem; background: #fffaf0; }
@media print { nav { display: none; } figure { break-inside: avoid; } }
"#;

/// Markdown (CommonMark + tables) to HTML, with figure paragraphs as `<figure>`s.
pub fn markdown_to_html(md: &str) -> String {
    let events: Vec<Event<'_>> = Parser::new_ext(md, Options::ENABLE_TABLES).collect();
    let mut out = String::new();
    pulldown_cmark::html::push_html(&mut out, figures(events).into_iter());
    out
}

/// Replaces every paragraph made only of images (and line breaks between them) by a
/// `<div class="figures">` of `<figure>`s whose caption is the image's alt text.
fn figures(events: Vec<Event<'_>>) -> Vec<Event<'_>> {
    let mut out = Vec::with_capacity(events.len());
    let mut i = 0;
    while i < events.len() {
        if matches!(events[i], Event::Start(Tag::Paragraph))
            && let Some((html, next)) = figure_paragraph(&events, i + 1)
        {
            out.push(Event::Html(html.into()));
            i = next;
            continue;
        }
        out.push(events[i].clone());
        i += 1;
    }
    out
}

/// The figures of the paragraph whose content starts at `i`, and the index after its end,
/// if it holds nothing but images.
fn figure_paragraph(events: &[Event<'_>], mut i: usize) -> Option<(String, usize)> {
    let mut html = String::from("<div class=\"figures\">\n");
    let mut any = false;
    while i < events.len() {
        match &events[i] {
            Event::End(TagEnd::Paragraph) => {
                html.push_str("</div>\n");
                return any.then_some((html, i + 1));
            }
            Event::SoftBreak | Event::HardBreak => i += 1,
            Event::Text(t) if t.trim().is_empty() => i += 1,
            Event::Start(Tag::Image { dest_url, .. }) => {
                let src = escape(dest_url);
                let mut caption = String::new();
                i += 1;
                while i < events.len() && !matches!(events[i], Event::End(TagEnd::Image)) {
                    if let Event::Text(t) | Event::Code(t) = &events[i] {
                        caption.push_str(t);
                    }
                    i += 1;
                }
                i += 1;
                let caption = escape(&caption);
                let _ = writeln!(
                    html,
                    "<figure><a href=\"{src}\"><img src=\"{src}\" alt=\"{caption}\"></a><figcaption>{caption}</figcaption></figure>"
                );
                any = true;
            }
            _ => return None,
        }
    }
    None
}

/// `s` with `& < > " '` escaped for HTML text and attribute values.
pub fn escape(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&#39;"),
            c => o.push(c),
        }
    }
    o
}

/// A GFM table: the first `text_columns` columns left-aligned (labels), the rest
/// right-aligned (numbers). Cells are Markdown inline text; `|` and line breaks in them
/// are escaped. `Display` writes it as Markdown.
#[derive(Debug, Clone)]
pub struct Table {
    header: Vec<String>,
    text_columns: usize,
    rows: Vec<Vec<String>>,
}

impl Table {
    /// A table with the column headings `header`.
    pub fn new(header: &[&str], text_columns: usize) -> Self {
        Self {
            header: header.iter().map(|s| s.to_string()).collect(),
            text_columns,
            rows: Vec::new(),
        }
    }

    /// Appends a row; missing cells are left empty, extra ones dropped.
    pub fn row(&mut self, cells: impl IntoIterator<Item = String>) {
        let mut r: Vec<String> = cells.into_iter().take(self.header.len()).collect();
        r.resize(self.header.len(), String::new());
        self.rows.push(r);
    }
}

fn cell(s: &str) -> String {
    s.replace('|', "\\|").replace('\n', " ")
}

impl fmt::Display for Table {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let line = |cells: &[String]| {
            let c: Vec<String> = cells.iter().map(|s| cell(s)).collect();
            format!("| {} |", c.join(" | "))
        };
        writeln!(f, "{}", line(&self.header))?;
        let rule: Vec<&str> = (0..self.header.len())
            .map(|i| {
                if i < self.text_columns {
                    ":---"
                } else {
                    "---:"
                }
            })
            .collect();
        writeln!(f, "|{}|", rule.join("|"))?;
        for r in &self.rows {
            writeln!(f, "{}", line(r))?;
        }
        Ok(())
    }
}

/// `v` with `decimals` decimals, or `n/a` when it is missing or not finite (a column that
/// needs the simulator's ground truth, on an exec plant).
pub fn num(v: Option<f64>, decimals: usize) -> String {
    match v {
        Some(x) if x.is_finite() => format!("{x:.decimals$}"),
        _ => "n/a".into(),
    }
}

/// Δ = ours − paper, signed, with `decimals` decimals (`n/a` without ours).
pub fn delta(ours: Option<f64>, paper: f64, decimals: usize) -> String {
    match ours {
        Some(x) if x.is_finite() => format!("{:+.decimals$}", x - paper),
        _ => "n/a".into(),
    }
}

/// Δ % = (ours − paper) / paper, signed, one decimal (`n/a` without ours or with paper 0).
pub fn delta_pct(ours: Option<f64>, paper: f64) -> String {
    match ours {
        Some(x) if x.is_finite() && paper != 0.0 => {
            format!("{:+.1} %", 100.0 * (x - paper) / paper)
        }
        _ => "n/a".into(),
    }
}

/// `{"ours", "paper", "delta", "delta_pct"}` for summary.json (null where `ours` is
/// missing).
pub fn compare_json(ours: Option<f64>, paper: f64) -> serde_json::Value {
    let ours = ours.filter(|x| x.is_finite());
    serde_json::json!({
        "ours": ours,
        "paper": paper,
        "delta": ours.map(|x| x - paper),
        "delta_pct": ours.filter(|_| paper != 0.0).map(|x| 100.0 * (x - paper) / paper),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn markdown_and_html_hold_every_section_in_order() {
        let mut r = Report::new("T <1>");
        r.intro = "intro".into();
        let mut t = Table::new(&["name", "ours", "paper"], 1);
        t.row(["a|b".to_string(), "1.00".into(), "2.00".into()]);
        r.push(Section::new("one", "First", format!("{t}")));
        r.push(Section::new(
            "two",
            "Second",
            "text\n\n![cap `x`](figures/a.svg)\n![b](b.svg)\n",
        ));
        let md = r.to_markdown();
        assert!(md.starts_with("# T <1>\n\nintro\n\n## First\n"));
        assert!(md.contains("| a\\|b | 1.00 | 2.00 |"));
        assert!(md.find("## First").unwrap() < md.find("## Second").unwrap());
        let html = r.to_html();
        assert!(html.contains("<title>T &lt;1&gt;</title>"));
        assert!(html.contains("<section id=\"one\">"));
        assert!(html.contains("<a href=\"#two\">Second</a>"));
        assert!(html.contains("<td style=\"text-align: left\">a|b</td>"));
        assert!(html.contains("text-align: right"));
        assert!(html.contains("<img src=\"figures/a.svg\" alt=\"cap x\">"));
        assert!(html.contains("<figcaption>b</figcaption>"));
        assert!(!html.contains("<p><img"));
        assert!(
            !html.contains("http"),
            "the page must not reach the network"
        );
    }

    #[test]
    fn paragraphs_with_text_and_an_image_stay_paragraphs() {
        let html = markdown_to_html("see ![a](a.svg) here\n");
        assert!(html.contains("<p>see <img"));
    }

    #[test]
    fn differences_and_missing_values() {
        assert_eq!(num(Some(1.234), 2), "1.23");
        assert_eq!(num(None, 2), "n/a");
        assert_eq!(num(Some(f64::NAN), 2), "n/a");
        assert_eq!(delta(Some(1.31), 1.09, 2), "+0.22");
        assert_eq!(delta(Some(1.0), 2.0, 1), "-1.0");
        assert_eq!(delta_pct(Some(1.1), 1.0), "+10.0 %");
        assert_eq!(delta_pct(Some(1.0), 0.0), "n/a");
        assert_eq!(delta_pct(None, 1.0), "n/a");
        let j = compare_json(Some(3.0), 2.0);
        assert_eq!(j["delta"], serde_json::json!(1.0));
        assert_eq!(j["delta_pct"], serde_json::json!(50.0));
        assert!(compare_json(None, 2.0)["ours"].is_null());
    }
}
