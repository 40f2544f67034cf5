//! The calibration report in a real browser: a simulated robot session
//! (`rigcal synth session`, `rigcal solve-session`), `rigcal report` on its
//! out dir, then headless Chromium on the pages: no script or load errors,
//! every plot decoded (the page's own check, read back with `--dump-dom`),
//! and a screenshot that is not blank. Every PNG holds data.
//!
//! Needs `/usr/bin/chromium` (Debian's `chromium`, installed by `.ci/run`):
//! without it the test fails when `CI` is set and is skipped, saying so,
//! otherwise.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use rigcal_tests::*;

const T: Duration = Duration::from_secs(300);
const CHROMIUM: &str = "/usr/bin/chromium";

fn chromium_or_skip() -> Option<PathBuf> {
    if Path::new(CHROMIUM).exists() {
        return Some(PathBuf::from(CHROMIUM));
    }
    if std::env::var_os("CI").is_some() {
        panic!("{CHROMIUM} is missing, and CI is set: .ci/run installs it (apt-get install --no-install-recommends chromium); the report's browser test needs it");
    }
    eprintln!(
        "SKIPPED the report's browser test: {CHROMIUM} not found (apt-get install --no-install-recommends chromium runs it; in CI it is required)"
    );
    None
}

/// Runs headless Chromium with a fresh profile; returns (stdout, stderr).
fn chromium(exe: &Path, sb: &Sandbox, tag: &str, args: &[&str]) -> (String, String) {
    let profile = sb.path(&format!("chromium-profile-{tag}"));
    let out = sb.path(&format!("chromium-{tag}.out"));
    let err = sb.path(&format!("chromium-{tag}.err"));
    // Output to files: a page's DOM is megabytes, more than a pipe holds
    // while the child is only polled.
    let child = Command::new(exe)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--enable-logging=stderr",
            "--v=0",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .args(args)
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(&out).unwrap())
        .stderr(std::fs::File::create(&err).unwrap())
        .spawn()
        .unwrap();
    let o = wait_bounded(child, Duration::from_secs(120));
    let stdout = String::from_utf8_lossy(&read(&out)).into_owned();
    let stderr = String::from_utf8_lossy(&read(&err)).into_owned();
    assert!(o.status.success(), "chromium {args:?} failed:\n{stderr}");
    (stdout, stderr)
}

/// The value of attribute `name` on the `#render-check` element of a DOM dump.
fn check_attr<'a>(dom: &'a str, name: &str) -> &'a str {
    let at = dom
        .find("id=\"render-check\"")
        .unwrap_or_else(|| panic!("no #render-check in the DOM:\n{:.2000}", dom));
    let tag_start = dom[..at].rfind('<').unwrap();
    let tag = &dom[tag_start..tag_start + dom[tag_start..].find('>').unwrap()];
    let key = format!("{name}=\"");
    let i = tag
        .find(&key)
        .unwrap_or_else(|| panic!("#render-check has no {name}: {tag}"))
        + key.len();
    &tag[i..i + tag[i..].find('"').unwrap()]
}

/// Pixels that are neither white nor grey: drawn data (axes, grid and text
/// are grey or black).
fn coloured_pixels(img: &image::RgbImage) -> usize {
    img.pixels()
        .filter(|p| {
            let [r, g, b] = p.0;
            r.max(g).max(b) - r.min(g).min(b) > 40
        })
        .count()
}

fn pngs_under(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            pngs_under(&p, out);
        } else if p.extension().is_some_and(|x| x == "png") {
            out.push(p);
        }
    }
}

/// The page renders in Chromium: no errors, every image decoded, and a
/// screenshot with content. Returns the screenshot's path.
fn check_page(exe: &Path, sb: &Sandbox, tag: &str, page: &Path) -> PathBuf {
    let html = String::from_utf8_lossy(&read(page)).into_owned();
    let images = html.matches("<img ").count();
    assert!(images > 0, "{}: no plots", page.display());
    assert!(
        !html.contains("http://") && !html.contains("https://") && !html.contains("src=\"report/"),
        "{}: the page must not load anything",
        page.display()
    );
    let url = format!("file://{}", page.display());
    let (dom, stderr) = chromium(
        exe,
        sb,
        &format!("{tag}-dom"),
        &["--virtual-time-budget=10000", "--dump-dom", &url],
    );
    assert_eq!(check_attr(&dom, "data-state"), "done", "{}", page.display());
    assert_eq!(check_attr(&dom, "data-images"), images.to_string());
    assert_eq!(
        check_attr(&dom, "data-loaded"),
        images.to_string(),
        "sizes: {}",
        check_attr(&dom, "data-sizes")
    );
    assert_eq!(check_attr(&dom, "data-errors"), "", "{}", page.display());
    for s in check_attr(&dom, "data-sizes").split(' ') {
        assert!(!s.starts_with("0x"), "an image did not decode: {s}");
    }
    for line in stderr.lines() {
        assert!(
            !(line.contains("CONSOLE") && (line.contains("Uncaught") || line.contains("rror"))),
            "console error: {line}"
        );
    }
    let shot = sb.path(&format!("{tag}-screenshot.png"));
    chromium(
        exe,
        sb,
        &format!("{tag}-shot"),
        &[
            "--window-size=1100,2400",
            "--hide-scrollbars",
            &format!("--screenshot={}", shot.display()),
            &url,
        ],
    );
    let img = image::open(&shot)
        .unwrap_or_else(|e| panic!("{}: {e}", shot.display()))
        .to_rgb8();
    // Not blank: text and tables (grey) cover a good part of it, and the
    // first plots' data (colour) shows.
    let inked = img
        .pixels()
        .filter(|p| p.0.iter().any(|c| *c < 200))
        .count();
    let coloured = coloured_pixels(&img);
    assert!(
        inked > img.width() as usize * img.height() as usize / 50 && coloured > 2000,
        "{}: the screenshot is (nearly) blank: {inked} inked and {coloured} coloured pixels",
        shot.display()
    );
    shot
}

#[test]
fn the_report_of_a_robot_session_renders_in_a_browser() {
    let Some(exe) = chromium_or_skip() else {
        return;
    };
    let sb = Sandbox::new("report");
    let session = sb.synth_session("1", &["--cameras", "rgb,ir_left"]);
    let out = sb.path("out");
    let o = sb.run(
        &[
            "solve-session",
            "--recording",
            session.join("session.mcap").to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        T,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let summary = read(&out.join("summary.json"));
    let calibration = read(&out.join("rgb/calibration.json"));
    let o = sb.run(&["report", out.to_str().unwrap()], T);
    assert!(o.status.success(), "{}", stderr(&o));
    // The report reads the results and never writes them.
    assert_eq!(read(&out.join("summary.json")), summary);
    assert_eq!(read(&out.join("rgb/calibration.json")), calibration);

    let mut pngs = Vec::new();
    pngs_under(&out, &mut pngs);
    pngs.sort();
    let names: Vec<String> = pngs
        .iter()
        .map(|p| p.strip_prefix(&out).unwrap().display().to_string())
        .collect();
    for want in [
        "report/session-scene-top.png",
        "report/session-scene-side.png",
        "report/session-mount-top.png",
        "report/session-mount-side.png",
        "rgb/report/residuals.png",
        "rgb/report/view_rms.png",
        "rgb/report/histogram.png",
        "rgb/report/coverage.png",
        "rgb/report/uncertainty.png",
        "rgb/report/distortion.png",
        "rgb/report/undistortion.png",
        "ir_left/report/residuals.png",
    ] {
        assert!(
            names.iter().any(|n| n == want),
            "{want} missing from {names:?}"
        );
    }
    for p in &pngs {
        let img = image::open(p).unwrap().to_rgb8();
        if p.ends_with("report/undistortion.png") {
            // A photograph, grey for a grey camera: not empty means many
            // grey levels.
            let levels: std::collections::BTreeSet<u8> = img.pixels().map(|px| px[1]).collect();
            assert!(
                levels.len() > 50,
                "{}: {} grey levels",
                p.display(),
                levels.len()
            );
            continue;
        }
        let n = coloured_pixels(&img);
        assert!(
            n > 300,
            "{}: an empty plot ({n} coloured pixels)",
            p.display()
        );
    }

    let shot = check_page(&exe, &sb, "top", &out.join("report.html"));
    check_page(&exe, &sb, "rgb", &out.join("rgb/report.html"));
    // Kept for people to look at when RIGCAL_KEEP_REPORT names a directory.
    if let Some(keep) = std::env::var_os("RIGCAL_KEEP_REPORT") {
        let keep = PathBuf::from(keep);
        std::fs::create_dir_all(&keep).unwrap();
        std::fs::copy(&shot, keep.join("report-screenshot.png")).unwrap();
        std::fs::copy(out.join("report.html"), keep.join("report.html")).unwrap();
    }
}
