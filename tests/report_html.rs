//! `rigcal verify`'s figures and its `index.html`, as a user gets them: the `small` preset through the binary
//! (generate → solve → verify), the pictures checked for what the current code draws, and the page opened in
//! a real headless browser (Chromium from the system packages) that must load it without a console message
//! and decode every picture. The figures the README shows (`docs/verify/`) are checked the same way.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use rigcal::verify::{draw, figures};

fn text(o: &std::process::Output) -> String {
    format!(
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// The `small --ideal` dataset, solved and verified once per test binary (under cargo's target tmp dir).
fn verified() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("report_html/small");
        if dir.exists() {
            std::fs::remove_dir_all(&dir).unwrap();
        }
        std::fs::create_dir_all(dir.parent().unwrap()).unwrap();
        let d = dir.to_str().unwrap();
        let o = common::rigcal(&[
            "generate",
            "--scenario",
            "small",
            "--ideal",
            "--quiet",
            "--out",
            d,
        ]);
        assert!(o.status.success(), "{}", text(&o));
        let o = common::rigcal(&["solve", d]);
        assert!(o.status.success(), "{}", text(&o));
        let o = common::rigcal(&["verify", d]);
        assert!(
            o.status.code() == Some(0) || o.status.code() == Some(1),
            "{}",
            text(&o)
        );
        assert!(
            String::from_utf8_lossy(&o.stdout).contains("page: "),
            "{}",
            text(&o)
        );
        dir
    })
}

fn report(dir: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(dir.join("verify/report.json")).unwrap()).unwrap()
}

fn paths(v: &serde_json::Value) -> Vec<PathBuf> {
    v.as_array()
        .map(|a| {
            a.iter()
                .map(|p| PathBuf::from(p.as_str().unwrap()))
                .collect()
        })
        .unwrap_or_default()
}

/// A top view's SVG as the current code writes it: its size, the title naming the sensor and frames, the
/// three legend entries, the scale bar and the axis titles in metres.
fn check_top_view_svg(svg: &str, lidar: &str) {
    assert!(
        svg.contains(r#"width="900""#) && svg.contains(r#"height="900""#),
        "{lidar}: not a 900 × 900 SVG"
    );
    for want in [
        format!("{lidar}: target returns in the vehicle frame, top view — frames "),
        "nominal pose (before calibration)".to_string(),
        "calibrated pose (after)".to_string(),
        "true target outline".to_string(),
        "y (m), vehicle frame: + to the left".to_string(),
        "x (m), vehicle frame: forward".to_string(),
    ] {
        assert!(svg.contains(&want), "{lidar}: {want:?} not in the SVG");
    }
    // A scale bar labelled in metres: `<text …>N m</text>`.
    assert!(
        svg.split("</text>").any(|t| t
            .rsplit('>')
            .next()
            .and_then(|n| n.trim().strip_suffix(" m"))
            .is_some_and(|n| n.parse::<f64>().is_ok_and(|v| v > 0.0))),
        "{lidar}: no scale bar label"
    );
    // The outlines are drawn after (over) the returns: no return comes between the first outline and the
    // scale bar's box (then the legend, with its own markers).
    let outline = svg
        .find(r##"stroke="#00963C""##)
        .unwrap_or_else(|| panic!("{lidar}: no outline drawn"));
    let returns = svg[..outline].matches("<circle").count();
    assert!(returns > 100, "{lidar}: {returns} returns drawn");
    let after = &svg[outline..];
    let before_scale = &after[..after.find("<rect").unwrap_or(after.len())];
    assert!(
        !before_scale.contains("<circle"),
        "{lidar}: a return is drawn over the outlines"
    );
}

/// A lidar-on-camera overlay as the current code writes it: the camera's size, the range colour bar, the
/// nominal rig's magenta cross in the legend, the title strip.
fn check_overlay_png(path: &Path, size: (u32, u32)) {
    let img = image::open(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .to_rgb8();
    assert_eq!(img.dimensions(), size, "{}", path.display());
    let [x0, y0, x1, y1] = figures::colour_bar_box(size);
    let mid = ((x0 + x1) / 2) as u32;
    let (top, bottom) = (
        img.get_pixel(mid, y0 as u32).0,
        img.get_pixel(mid, (y1 - 1) as u32).0,
    );
    assert_eq!(top, draw::ramp(1.0), "{}: colour bar top", path.display());
    assert_eq!(
        bottom,
        draw::ramp(0.0),
        "{}: colour bar bottom",
        path.display()
    );
    // The legend's cross (bottom left) in the nominal rig's colour.
    let (cx, cy) = (18, size.1 - 50 + 32);
    assert_eq!(
        img.get_pixel(cx, cy).0,
        figures::OVERLAY_NOMINAL_COLOUR,
        "{}: legend cross",
        path.display()
    );
}

#[test]
fn verify_pictures_are_the_current_figures() {
    let dir = verified();
    let r = report(dir);
    let pictures = paths(&r["pictures"]);
    let svgs = paths(&r["vector_pictures"]);
    let overlays: Vec<&PathBuf> = pictures
        .iter()
        .filter(|p| {
            p.file_name()
                .unwrap()
                .to_str()
                .unwrap()
                .starts_with("lidar_on_camera_")
        })
        .collect();
    assert!(!overlays.is_empty(), "{pictures:?}");
    for p in &overlays {
        check_overlay_png(p, (720, 576));
    }
    for lidar in ["lidar_left", "lidar_right"] {
        let png = dir.join(format!("verify/{lidar}_before_after.png"));
        let svg = dir.join(format!("verify/{lidar}_before_after.svg"));
        assert!(pictures.contains(&png), "{png:?} not in {pictures:?}");
        assert!(svgs.contains(&svg), "{svg:?} not in {svgs:?}");
        let img = image::open(&png).unwrap();
        assert_eq!((img.width(), img.height()), figures::TOP_VIEW_SIZE);
        check_top_view_svg(&std::fs::read_to_string(&svg).unwrap(), lidar);
    }
    // The page embeds every picture (a top view as its SVG) and fetches nothing.
    let html = std::fs::read_to_string(dir.join("verify/index.html")).unwrap();
    assert_eq!(
        html.matches("<img src=\"data:image/").count(),
        pictures.len()
    );
    assert_eq!(
        html.matches("<img src=\"data:image/svg+xml;base64,")
            .count(),
        svgs.len()
    );
    for bad in ["http://", "https://", "src=\"file:", "href="] {
        assert!(!html.contains(bad), "index.html holds {bad}");
    }
    // The tables of report.md, every row: each Markdown table row is an HTML table row.
    let md = std::fs::read_to_string(dir.join("verify/report.md")).unwrap();
    let md_rows = md
        .lines()
        .filter(|l| l.starts_with('|') && !l.starts_with("|---"))
        .count();
    assert!(md_rows > 5, "{md}");
    assert_eq!(html.matches("<tr>").count(), md_rows);
    assert!(html.contains("id=\"rigcal-verdict\""));
}

/// Chromium on PATH (`chromium`, `chromium-browser`, `google-chrome`), or `RIGCAL_CHROMIUM`.
fn chromium() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("RIGCAL_CHROMIUM") {
        return Some(PathBuf::from(p));
    }
    let path = std::env::var_os("PATH")?;
    ["chromium", "chromium-browser", "google-chrome"]
        .iter()
        .flat_map(|name| std::env::split_paths(&path).map(move |d| d.join(name)))
        .find(|p| p.is_file())
}

/// Opens `page` in headless Chromium; returns the DOM after the load event and the console messages.
fn open_in_chromium(chromium: &Path, page: &Path) -> (String, Vec<String>) {
    let profile = tempfile::tempdir().unwrap();
    let outputs = tempfile::tempdir().unwrap();
    let (dom_path, stderr_path) = (
        outputs.path().join("dom.html"),
        outputs.path().join("stderr.txt"),
    );
    let url = format!("file://{}", page.canonicalize().unwrap().display());
    let mut child = Command::new(chromium)
        .args([
            "--headless",
            "--disable-gpu",
            "--no-sandbox",
            "--no-first-run",
            "--enable-logging=stderr",
            "--v=0",
            &format!("--user-data-dir={}", profile.path().display()),
            "--dump-dom",
            &url,
        ])
        // To files: a DOM of megabytes fills a pipe that nobody reads while we wait.
        .stdout(std::fs::File::create(&dom_path).unwrap())
        .stderr(std::fs::File::create(&stderr_path).unwrap())
        .spawn()
        .unwrap_or_else(|e| panic!("{}: {e}", chromium.display()));
    let start = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if start.elapsed() > Duration::from_secs(120) {
            child.kill().unwrap();
            panic!("Chromium did not finish in 120 s on {url}");
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    let stderr = std::fs::read_to_string(&stderr_path).unwrap();
    assert!(status.success(), "Chromium exit {status:?}:\n{stderr}");
    let console = stderr
        .lines()
        .filter(|l| l.contains(":CONSOLE"))
        .map(str::to_string)
        .collect();
    (std::fs::read_to_string(&dom_path).unwrap(), console)
}

/// The text of `<span id="ID">…</span>` in a dumped DOM.
fn span(dom: &str, id: &str) -> Option<String> {
    let start = dom.find(&format!("<span id=\"{id}\">"))?;
    let rest = &dom[start..];
    let rest = &rest[rest.find('>')? + 1..];
    Some(rest[..rest.find("</span>")?].to_string())
}

#[test]
fn the_verify_page_opens_in_headless_chromium() {
    let Some(chromium) = chromium() else {
        common::cannot_run(
            "browser",
            "no Chromium on PATH (chromium, chromium-browser, google-chrome) and RIGCAL_CHROMIUM unset; \
             install it: apt-get install -y chromium",
        );
        return;
    };
    let dir = verified();
    let n = paths(&report(dir)["pictures"]).len();
    assert!(n > 0);
    let page = dir.join("verify/index.html");
    let (dom, console) = open_in_chromium(&chromium, &page);
    assert!(
        console.is_empty(),
        "console messages:\n{}",
        console.join("\n")
    );
    assert_eq!(
        span(&dom, "rigcal-images-ok").as_deref(),
        Some(format!("{n}/{n}").as_str()),
        "not every picture was shown:\n{}",
        &dom[..dom.len().min(3000)]
    );
    assert_eq!(span(&dom, "rigcal-errors").as_deref(), Some(""));
    assert!(dom.contains("id=\"rigcal-verdict\""));

    // The same check sees a broken page: a picture that does not decode and one fetched from outside (which
    // the page's Content-Security-Policy blocks, with a console message).
    let html = std::fs::read_to_string(&page).unwrap();
    let broken = html.replacen(
        "<h1>",
        "<img src=\"data:image/png;base64,AAAA\"><img src=\"https://example.invalid/x.png\"><h1>",
        1,
    );
    let broken_page = dir.join("verify/broken.html");
    std::fs::write(&broken_page, broken).unwrap();
    let (dom, console) = open_in_chromium(&chromium, &broken_page);
    std::fs::remove_file(&broken_page).unwrap();
    assert_eq!(
        span(&dom, "rigcal-images-ok").as_deref(),
        Some(format!("{n}/{}", n + 2).as_str())
    );
    assert!(
        console
            .iter()
            .any(|l| l.contains("Content Security Policy")),
        "{console:?}"
    );
}

/// The README's figures (`docs/verify/`, made by the command the README names) are the current code's.
#[test]
fn the_readme_figures_are_the_current_figures() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let readme = std::fs::read_to_string(root.join("README.md")).unwrap();
    let top = "docs/verify/lidar_left_before_after.svg";
    let overlay = "docs/verify/lidar_on_camera_000008.png";
    for f in [top, overlay] {
        assert!(
            readme.contains(&format!("]({f})")),
            "README does not show {f}"
        );
    }
    check_top_view_svg(
        &std::fs::read_to_string(root.join(top)).unwrap(),
        "lidar_left",
    );
    check_overlay_png(&root.join(overlay), (720, 576));
    let total: u64 = std::fs::read_dir(root.join("docs/verify"))
        .unwrap()
        .map(|e| e.unwrap().metadata().unwrap().len())
        .sum();
    assert!(total < 600_000, "docs/verify holds {total} bytes");
}

/// Without Chromium the browser test does not pass silently: listed in `tests/allowed_skips.txt`, it prints
/// its `SKIPPED … [browser]` line with the reason and the install command (and `.ci/run` fails on that line);
/// unlisted, it fails. Runs it as a child process with an empty `PATH`.
#[test]
fn the_browser_test_without_chromium_says_why() {
    let test = "the_verify_page_opens_in_headless_chromium";
    let out = Command::new(std::env::current_exe().unwrap())
        .args(["--exact", test, "--test-threads", "1"])
        .env("PATH", "")
        .env_remove("RIGCAL_CHROMIUM")
        .output()
        .unwrap();
    let output = text(&out);
    let list =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join(common::ALLOWED_SKIPS))
            .unwrap();
    let name = format!("report_html::{test}");
    if common::is_listed(&list, &name) {
        common::assert_ran_one_test(&out, true);
        assert!(
            output.contains(&format!("SKIPPED {name} [browser]: no Chromium on PATH"))
                && output.contains("apt-get install -y chromium"),
            "{output}"
        );
    } else {
        common::assert_ran_one_test(&out, false);
        assert!(output.contains(&format!("{name} cannot run")), "{output}");
    }
}
