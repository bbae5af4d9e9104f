//! `verify/index.html`: one self-contained page a browser opens from disk — the verdict, the tables of
//! `report.md` (rendered from the very Markdown [`super::to_markdown`] writes), every picture embedded as a
//! `data:` URI (a top view as its SVG), and `report.json` folded at the end. CSS is inline, nothing is fetched
//! (a Content-Security-Policy forbids anything but `data:` images, inline style and inline script).
//!
//! One inline script checks the page once it has loaded: it counts the pictures the browser could decode and
//! writes `N/M` into `<span id="rigcal-images-ok">` (and any script error into `<span id="rigcal-errors">`), so
//! a reader sees that every picture is there, and a test reads it from headless Chromium's `--dump-dom`.

use std::collections::BTreeMap;
use std::path::Path;

use super::{VerifyError, VerifyReport};

/// The page's file name in verify's output directory.
pub const INDEX_FILE: &str = "index.html";
/// The id of the element the page's check writes `N/M` decoded pictures into.
pub const IMAGES_OK_ID: &str = "rigcal-images-ok";
/// The id of the element the page's check writes script errors into (empty when none).
pub const ERRORS_ID: &str = "rigcal-errors";

const STYLE: &str = "body{font-family:system-ui,-apple-system,'Segoe UI',sans-serif;margin:2em auto;\
max-width:1100px;padding:0 1em;color:#1d1d1f;line-height:1.45}\
h1{font-size:1.6em;margin-bottom:.2em}h2{font-size:1.25em;margin-top:1.8em;border-bottom:1px solid #ddd}\
table{border-collapse:collapse;margin:.8em 0;font-size:.92em}\
th,td{border:1px solid #ccc;padding:.25em .6em;text-align:left;vertical-align:top}\
th{background:#f2f2f2}td{font-variant-numeric:tabular-nums}\
code{background:#f4f4f4;padding:0 .25em;border-radius:3px}\
.verdict{font-size:1.3em;font-weight:600;padding:.5em .9em;border-radius:6px;display:inline-block}\
.pass{background:#d8f3dc;color:#1b5e20}.fail{background:#fde2e1;color:#8b1a1a}\
.none{background:#eef;color:#223}\
figure{margin:1.2em 0}figure img{max-width:100%;height:auto;border:1px solid #ddd}\
figcaption{font-size:.9em;color:#555}pre{background:#f7f7f7;padding:1em;overflow-x:auto;font-size:.85em}\
.check{font-size:.9em;color:#555}";

const CHECK_SCRIPT: &str = "(function(){var errors=[];\
window.addEventListener('error',function(e){errors.push(String(e.message||e.type));},true);\
window.addEventListener('load',function(){var imgs=document.images,ok=0;\
for(var i=0;i<imgs.length;i++){if(imgs[i].complete&&imgs[i].naturalWidth>0){ok++;}}\
document.getElementById('rigcal-images-ok').textContent=ok+'/'+imgs.length;\
document.getElementById('rigcal-errors').textContent=errors.join('; ');});})();";

/// Standard base64 (RFC 4648, padded).
pub fn base64(bytes: &[u8]) -> String {
    const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut s = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for c in bytes.chunks(3) {
        let n = (u32::from(c[0]) << 16)
            | (u32::from(*c.get(1).unwrap_or(&0)) << 8)
            | u32::from(*c.get(2).unwrap_or(&0));
        for (k, shift) in [18, 12, 6, 0].into_iter().enumerate() {
            if k <= c.len() {
                s.push(char::from(A[((n >> shift) & 63) as usize]));
            } else {
                s.push('=');
            }
        }
    }
    s
}

/// `s` with `& < > " '` escaped for HTML text and attributes.
fn escape(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for ch in s.chars() {
        match ch {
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

/// Inline Markdown of one line as HTML: escaped text, `**strong**`, `` `code` `` and `\|` (a table's pipe).
fn inline(s: &str) -> String {
    let s = escape(&s.replace("\\|", "|"));
    let mut out = String::new();
    let (mut strong, mut code) = (false, false);
    let mut chars = s.chars().peekable();
    while let Some(c) = chars.next() {
        if c == '`' {
            out.push_str(if code { "</code>" } else { "<code>" });
            code = !code;
        } else if !code && c == '*' && chars.peek() == Some(&'*') {
            chars.next();
            out.push_str(if strong { "</strong>" } else { "<strong>" });
            strong = !strong;
        } else {
            out.push(c);
        }
    }
    // An unmatched marker closes at the end of the line.
    if code {
        out.push_str("</code>");
    }
    if strong {
        out.push_str("</strong>");
    }
    out
}

/// The cells of a Markdown table row `| a | b \| c |` (an escaped pipe stays in its cell).
fn cells(row: &str) -> Vec<String> {
    let row = row.trim();
    let row = row.strip_prefix('|').unwrap_or(row);
    let mut cells = Vec::new();
    let mut cur = String::new();
    let mut chars = row.chars().peekable();
    while let Some(c) = chars.next() {
        match c {
            '\\' if chars.peek() == Some(&'|') => {
                chars.next();
                cur.push_str("\\|");
            }
            '|' => cells.push(std::mem::take(&mut cur).trim().to_string()),
            c => cur.push(c),
        }
    }
    if !cur.trim().is_empty() {
        cells.push(cur.trim().to_string());
    }
    cells
}

fn is_separator(row: &str) -> bool {
    let r = row.trim();
    r.starts_with('|') && r.chars().all(|c| matches!(c, '|' | '-' | ':' | ' '))
}

/// A picture line `![alt](src)`: `(alt, src)`.
fn picture(line: &str) -> Option<(&str, &str)> {
    let rest = line.trim().strip_prefix("![")?;
    let (alt, rest) = rest.split_once("](")?;
    Some((alt, rest.strip_suffix(')')?))
}

/// The subset of Markdown that [`super::to_markdown`] writes — `#`/`##` headings, pipe tables, `- ` lists,
/// paragraphs, `**bold**`, `` `code` ``, `![alt](src)` pictures — as HTML. A picture's `src` is looked up
/// in `images` (file name → `data:` URI); a picture not there is named as missing in the page.
fn markdown_to_html(md: &str, images: &BTreeMap<String, String>) -> String {
    let mut out = String::new();
    let lines: Vec<&str> = md.lines().collect();
    let mut i = 0;
    let mut paragraph: Vec<String> = Vec::new();
    let flush = |p: &mut Vec<String>, out: &mut String| {
        if !p.is_empty() {
            out.push_str(&format!("<p>{}</p>\n", p.join(" ")));
            p.clear();
        }
    };
    while i < lines.len() {
        let line = lines[i];
        let t = line.trim();
        if t.is_empty() {
            flush(&mut paragraph, &mut out);
            i += 1;
        } else if let Some(h) = t.strip_prefix("## ") {
            flush(&mut paragraph, &mut out);
            out.push_str(&format!("<h2>{}</h2>\n", inline(h)));
            i += 1;
        } else if let Some(h) = t.strip_prefix("# ") {
            flush(&mut paragraph, &mut out);
            out.push_str(&format!("<h1>{}</h1>\n", inline(h)));
            i += 1;
        } else if t.starts_with('|') {
            flush(&mut paragraph, &mut out);
            out.push_str("<table>\n");
            let mut header = true;
            while i < lines.len() && lines[i].trim().starts_with('|') {
                let row = lines[i];
                i += 1;
                if is_separator(row) {
                    continue;
                }
                let tag = if header && i < lines.len() && is_separator(lines[i]) {
                    "th"
                } else {
                    "td"
                };
                header = false;
                out.push_str("<tr>");
                for c in cells(row) {
                    out.push_str(&format!("<{tag}>{}</{tag}>", inline(&c)));
                }
                out.push_str("</tr>\n");
            }
            out.push_str("</table>\n");
        } else if t.starts_with("- ") {
            flush(&mut paragraph, &mut out);
            out.push_str("<ul>\n");
            while i < lines.len() && lines[i].trim().starts_with("- ") {
                out.push_str(&format!("<li>{}</li>\n", inline(&lines[i].trim()[2..])));
                i += 1;
            }
            out.push_str("</ul>\n");
        } else if let Some((alt, src)) = picture(t) {
            flush(&mut paragraph, &mut out);
            match images.get(src) {
                Some(uri) => out.push_str(&format!(
                    "<figure><img src=\"{uri}\" alt=\"{a}\"><figcaption>{a}</figcaption></figure>\n",
                    a = escape(alt)
                )),
                None => out.push_str(&format!(
                    "<p class=\"check\">picture {} could not be embedded</p>\n",
                    escape(src)
                )),
            }
            i += 1;
        } else {
            paragraph.push(inline(t));
            i += 1;
        }
    }
    flush(&mut paragraph, &mut out);
    out
}

fn data_uri(path: &Path) -> Result<String, VerifyError> {
    let bytes = std::fs::read(path).map_err(|source| VerifyError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mime = match path.extension().and_then(|e| e.to_str()) {
        Some("svg") => "image/svg+xml",
        Some("png") => "image/png",
        _ => {
            return Err(VerifyError::Input {
                path: path.to_path_buf(),
                message: "a picture is PNG or SVG".into(),
            })
        }
    };
    Ok(format!("data:{mime};base64,{}", base64(&bytes)))
}

/// The page: `markdown` is the report's [`super::to_markdown`], `json` its `report.json`. Every picture of
/// the report is read back and embedded; a top view whose SVG the report lists is embedded as the SVG.
pub fn page(report: &VerifyReport, markdown: &str, json: &str) -> Result<String, VerifyError> {
    let name = |p: &Path| {
        p.file_name()
            .and_then(|n| n.to_str())
            .unwrap_or_default()
            .to_string()
    };
    let mut images = BTreeMap::new();
    for p in &report.pictures {
        let svg = report
            .vector_pictures
            .iter()
            .find(|s| s.file_stem() == p.file_stem() && s.parent() == p.parent());
        images.insert(name(p), data_uri(svg.unwrap_or(p))?);
    }
    let (class, verdict) = if !report.has_ground_truth {
        (
            "none",
            "No ground truth (a real recording): residuals only, no PASS/FAIL verdict".to_string(),
        )
    } else if report.passed() {
        ("pass", "PASS".to_string())
    } else {
        (
            "fail",
            format!(
                "FAIL — {} violation{}",
                report.violations.len(),
                if report.violations.len() == 1 {
                    ""
                } else {
                    "s"
                }
            ),
        )
    };
    let title = format!("rigcal verify — {}", report.dataset.display());
    let mut s = String::new();
    s.push_str("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n");
    s.push_str(
        "<meta http-equiv=\"Content-Security-Policy\" content=\"default-src 'none'; img-src data:; \
         style-src 'unsafe-inline'; script-src 'unsafe-inline'\">\n",
    );
    s.push_str("<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n");
    s.push_str(&format!("<title>{}</title>\n", escape(&title)));
    s.push_str(&format!("<style>{STYLE}</style>\n</head>\n<body>\n"));
    let banner = format!(
        "<p class=\"verdict {class}\" id=\"rigcal-verdict\">{}</p>\n\
         <p class=\"check\">Pictures shown: <span id=\"{IMAGES_OK_ID}\">(the check needs JavaScript)</span> \
         <span id=\"{ERRORS_ID}\"></span></p>\n",
        escape(&verdict)
    );
    // The verdict under the report's title (first, where the Markdown has none).
    let body = markdown_to_html(markdown, &images);
    match body.find("</h1>\n") {
        Some(i) => {
            let (head, rest) = body.split_at(i + "</h1>\n".len());
            s.push_str(head);
            s.push_str(&banner);
            s.push_str(rest);
        }
        None => {
            s.push_str(&banner);
            s.push_str(&body);
        }
    }
    s.push_str(&format!(
        "<h2>report.json</h2>\n<details><summary>the whole report as JSON</summary><pre>{}</pre></details>\n",
        escape(json)
    ));
    s.push_str(&format!(
        "<script>{CHECK_SCRIPT}</script>\n</body>\n</html>\n"
    ));
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_matches_rfc_4648() {
        for (raw, enc) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(base64(raw.as_bytes()), enc, "{raw}");
        }
        assert_eq!(base64(&[0xff, 0xfe, 0xfd]), "//79");
    }

    #[test]
    fn the_markdown_subset_renders_with_every_table_cell() {
        let md = "# rigcal verify\n\ndataset `d`, calibration `c`\n\n**Verdict: FAIL**\n\n\
                  | a | max \\|err/σ\\| |\n|---|---|\n| 1 <x> | 2 |\n| 3 | 4 |\n\n- one\n- two\n\n\
                  ![p.png](p.png)\n![q.png](q.png)\n";
        let images =
            BTreeMap::from([("p.png".to_string(), "data:image/png;base64,AA".to_string())]);
        let h = markdown_to_html(md, &images);
        assert!(h.contains("<h1>rigcal verify</h1>"), "{h}");
        assert!(
            h.contains("<p>dataset <code>d</code>, calibration <code>c</code></p>"),
            "{h}"
        );
        assert!(h.contains("<strong>Verdict: FAIL</strong>"), "{h}");
        assert!(h.contains("<tr><th>a</th><th>max |err/σ|</th></tr>"), "{h}");
        assert!(h.contains("<tr><td>1 &lt;x&gt;</td><td>2</td></tr>"), "{h}");
        assert_eq!(h.matches("<tr>").count(), 3, "{h}");
        assert!(h.contains("<li>one</li>\n<li>two</li>"), "{h}");
        assert!(
            h.contains("<img src=\"data:image/png;base64,AA\" alt=\"p.png\">"),
            "{h}"
        );
        assert!(h.contains("picture q.png could not be embedded"), "{h}");
    }

    #[test]
    fn escaping_keeps_markup_out() {
        assert_eq!(
            escape("<a href=\"x\">&'"),
            "&lt;a href=&quot;x&quot;&gt;&amp;&#39;"
        );
        assert_eq!(cells("| a \\| b | c |"), vec!["a \\| b", "c"]);
    }
}
