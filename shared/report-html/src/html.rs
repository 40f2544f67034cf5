//! The page: one self-contained HTML document (styles inline, plots as PNG
//! data URIs, one small script that records in the page whether every plot
//! decoded, for tests and for anyone wondering).

use std::fmt::Write;
use std::path::Path;

use base64::Engine;
use rigcal_report::extrinsics::{ExtrinsicEntry, SkippedMethod};

use crate::draw::Plot;
use crate::input::{isometry, CameraResult, SessionInput};

/// What one page shows.
pub(crate) struct Page<'a> {
    pub dir: &'a Path,
    pub title: String,
    pub session: Option<(&'a SessionInput, &'a [Plot])>,
    pub cameras: &'a [(&'a CameraResult, &'a [Plot])],
    /// Camera files that could not be read, as sentences.
    pub unreadable: &'a [String],
}

fn esc(s: &str) -> String {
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

fn anchor(s: &str) -> String {
    s.chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '-' })
        .collect()
}

const STYLE: &str = "body{font-family:'DejaVu Sans',Verdana,sans-serif;max-width:1040px;margin:0 auto;padding:16px;color:#222;background:#fff;line-height:1.4}
h1{font-size:1.6em;margin-bottom:0.2em}h2{border-bottom:2px solid #ccc;padding-bottom:4px;margin-top:2em}h3{margin-top:1.6em}
table{border-collapse:collapse;margin:8px 0}td,th{border:1px solid #ccc;padding:3px 8px;text-align:right}th{background:#f2f2f2}td.l,th.l{text-align:left}
figure{margin:16px 0}figure img{max-width:100%;height:auto;border:1px solid #ddd}figcaption{font-size:0.92em;color:#444;margin-top:4px}
.note{background:#fff7e0;border-left:4px solid #e0a000;padding:6px 10px;margin:6px 0}.problem{background:#fde8e8;border-left:4px solid #c00;padding:6px 10px;margin:6px 0}
.meta{color:#555;font-size:0.92em}#render-check{color:#888;font-size:0.8em;margin-top:3em}";

/// Records script errors from the start, then at `load` writes into
/// `#render-check` how many images decoded, their sizes and the errors.
const SCRIPT_HEAD: &str = "<script>window.__reportErrors=[];window.addEventListener('error',function(e){var t=e.target;window.__reportErrors.push(t&&t.tagName?('failed to load '+t.tagName+(t.alt?' '+t.alt:'')):String(e.message));},true);</script>";
const SCRIPT_TAIL: &str = "<script>(function(){function record(){var c=document.getElementById('render-check'),im=document.images,ok=0,sizes=[];for(var i=0;i<im.length;i++){if(im[i].complete&&im[i].naturalWidth>0)ok++;sizes.push(im[i].naturalWidth+'x'+im[i].naturalHeight);}var err=window.__reportErrors;c.setAttribute('data-images',im.length);c.setAttribute('data-loaded',ok);c.setAttribute('data-sizes',sizes.join(' '));c.setAttribute('data-errors',err.join(' | '));c.setAttribute('data-state','done');c.textContent=ok+' of '+im.length+' plots decoded in this browser'+(err.length?'; errors: '+err.join('; '):'');}if(document.readyState==='complete')record();else window.addEventListener('load',record);})();</script>";

pub(crate) fn page(p: &Page) -> String {
    let mut h = String::new();
    let _ = write!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><meta name=\"viewport\" content=\"width=device-width, initial-scale=1\"><title>{}</title><style>{STYLE}</style>{SCRIPT_HEAD}</head><body>\n<h1>{}</h1>\n<p class=\"meta\">Made by rigcal {} from the result files beside this page alone; the plots are also PNG files in <code>report/</code> beside each report.html.</p>\n",
        esc(&p.title),
        esc(&p.title),
        env!("CARGO_PKG_VERSION")
    );
    if p.session.is_some() || p.cameras.len() > 1 {
        h.push_str("<nav><ul>");
        if p.session.is_some() {
            h.push_str("<li><a href=\"#session\">Robot session: camera-to-base and camera-to-camera</a></li>");
        }
        for (c, _) in p.cameras {
            let _ = write!(
                h,
                "<li><a href=\"#camera-{}\">Camera {}</a></li>",
                anchor(&c.id),
                esc(&c.id)
            );
        }
        h.push_str("</ul></nav>\n");
    }
    for u in p.unreadable {
        let _ = writeln!(h, "<p class=\"problem\">{}</p>", esc(u));
    }
    if let Some((s, plots)) = p.session {
        session(&mut h, s, plots);
    }
    for (c, plots) in p.cameras {
        camera(&mut h, c, plots);
    }
    h.push_str("<p id=\"render-check\" data-state=\"pending\">(the plots' check runs when the page has loaded)</p>\n");
    h.push_str(SCRIPT_TAIL);
    h.push_str("\n</body></html>\n");
    // Paths in notes are said relative to the result directory, so the page
    // is the same wherever the directory is (rigcal run and solve-session
    // give byte-identical reports of the same result).
    let prefix = format!("{}/", esc(&p.dir.display().to_string()));
    if prefix.len() > 1 {
        h = h.replace(&prefix, "");
    }
    h
}

fn figures(h: &mut String, plots: &[Plot]) {
    let engine = base64::engine::general_purpose::STANDARD;
    for plot in plots {
        let _ = write!(
            h,
            "<figure><img src=\"data:image/png;base64,{}\" width=\"{}\" height=\"{}\" alt=\"{}\"><figcaption><b>{}</b> ({}). {}</figcaption></figure>\n",
            engine.encode(&plot.png),
            plot.size.0,
            plot.size.1,
            esc(&plot.title),
            esc(&plot.title),
            esc(&format!("report/{}", plot.file_name)),
            esc(&plot.caption)
        );
    }
}

fn sd(v: Option<f64>, digits: usize) -> String {
    v.filter(|x| x.is_finite())
        .map_or("-".into(), |x| format!("{x:.digits$}"))
}

fn extrinsics_table(h: &mut String, entries: &[ExtrinsicEntry]) {
    h.push_str("<table><tr><th class=\"l\">parent &larr; child</th><th class=\"l\">method</th><th>x (mm)</th><th>y (mm)</th><th>z (mm)</th><th>roll (deg)</th><th>pitch (deg)</th><th>yaw (deg)</th></tr>\n");
    for e in entries {
        let t = isometry(&e.matrix);
        let (r, pi, y) = t.rotation.euler_angles();
        let s = &e.std_dev;
        let cell = |v: f64, s: Option<f64>, d: usize| format!("{v:.d$} &plusmn; {}", sd(s, d));
        let _ = writeln!(
            h,
            "<tr><td class=\"l\">{} &larr; {}</td><td class=\"l\">{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            esc(&e.parent),
            esc(&e.child),
            esc(&e.method),
            cell(t.translation.x * 1e3, s.x_mm, 1),
            cell(t.translation.y * 1e3, s.y_mm, 1),
            cell(t.translation.z * 1e3, s.z_mm, 1),
            cell(r.to_degrees(), s.roll_deg, 3),
            cell(pi.to_degrees(), s.pitch_deg, 3),
            cell(y.to_degrees(), s.yaw_deg, 3),
        );
    }
    h.push_str("</table>\n<p class=\"meta\">Translation of the child's origin in the parent frame; angles: R = Rz(yaw) Ry(pitch) Rx(roll) of the matrix; &plusmn; 1 sigma about the parent's axes; - where the method gives none.</p>\n");
    let notes: Vec<_> = entries.iter().filter(|e| !e.notes.is_empty()).collect();
    if !notes.is_empty() {
        h.push_str("<details><summary>Notes of the estimates</summary><ul>");
        for e in notes {
            for n in &e.notes {
                let _ = write!(h, "<li><b>{}</b>: {}</li>", esc(&e.method), esc(n));
            }
        }
        h.push_str("</ul></details>\n");
    }
}

fn skipped_list(h: &mut String, skipped: &[SkippedMethod]) {
    if skipped.is_empty() {
        return;
    }
    h.push_str("<h3>Methods that could not run</h3><ul>");
    for s in skipped {
        let _ = write!(
            h,
            "<li><b>{}</b> for {}: {}</li>",
            esc(&s.method),
            esc(&s.child),
            esc(&s.reason)
        );
    }
    h.push_str("</ul>\n");
}

fn session(h: &mut String, s: &SessionInput, plots: &[Plot]) {
    h.push_str("<section id=\"session\"><h2>Robot session</h2>\n");
    for n in &s.notes_for_report {
        let _ = writeln!(h, "<p class=\"note\">{}</p>", esc(n));
    }
    if s.extrinsics.is_empty() {
        h.push_str("<p>No extrinsic estimate in summary.json.</p>\n");
    } else {
        h.push_str("<h3>Extrinsics (summary.json)</h3>\n");
        extrinsics_table(h, &s.extrinsics);
    }
    skipped_list(h, &s.skipped);
    if !s.notes.is_empty() {
        h.push_str("<h3>Session notes</h3><ul>");
        for n in &s.notes {
            let _ = write!(h, "<li>{}</li>", esc(n));
        }
        h.push_str("</ul>\n");
    }
    figures(h, plots);
    h.push_str("</section>\n");
}

fn camera(h: &mut String, c: &CameraResult, plots: &[Plot]) {
    let _ = writeln!(
        h,
        "<section id=\"camera-{}\"><h2>Camera {}</h2>",
        anchor(&c.id),
        esc(&c.id)
    );
    let used = c.views.iter().filter(|v| v.used).count();
    let _ = writeln!(
        h,
        "<p>Model <b>{}</b>, image {} x {} px, RMS reprojection error <b>{}</b> px over {} corners of {} used view(s) of {}; residual sigma {} px per coordinate.{}</p>",
        esc(&c.model),
        c.image_size[0],
        c.image_size[1],
        sd(c.rms_px, 3),
        c.corners_used.map_or("-".into(), |n| n.to_string()),
        used,
        c.views.len(),
        sd(c.residual_sigma_px, 3),
        c.rigcal_version
            .as_ref()
            .map_or(String::new(), |v| format!(" Written by rigcal {}.", esc(v)))
    );
    for n in &c.notes {
        let _ = writeln!(h, "<p class=\"note\">{}</p>", esc(n));
    }
    if let Some(cam) = &c.camera {
        h.push_str(
            "<table><tr><th class=\"l\">parameter</th><th>value</th><th>1 sigma</th></tr>\n",
        );
        let names = cam.model.param_names();
        for (n, v) in names.iter().zip(cam.params()) {
            let s = c.std_dev.iter().find(|(k, _)| k == n).and_then(|(_, s)| *s);
            let unit = if ["fx", "fy", "cx", "cy"].contains(n) {
                " (px)"
            } else {
                ""
            };
            let _ = writeln!(
                h,
                "<tr><td class=\"l\">{}{}</td><td>{}</td><td>{}</td></tr>",
                esc(n),
                unit,
                format_args!("{v:.6}"),
                if s == Some(0.0) {
                    "fixed".into()
                } else {
                    sd(s, 6)
                }
            );
        }
        h.push_str("</table>\n");
    }
    if !c.warnings.is_empty() {
        h.push_str("<h3>Warnings</h3><ul>");
        for w in &c.warnings {
            let _ = write!(
                h,
                "<li><code>{}</code>: {}</li>",
                esc(&w.code),
                esc(&w.message)
            );
        }
        h.push_str("</ul>\n");
    }
    if !c.removed.is_empty() {
        let views = c.removed.iter().filter(|r| r.corner.is_none()).count();
        let _ = write!(
            h,
            "<details><summary>Removed: {} view(s) and {} corner(s) (click for the list)</summary><ul>",
            views,
            c.removed.len() - views
        );
        for r in &c.removed {
            let _ = write!(
                h,
                "<li>{}{}: {}</li>",
                esc(&r.view),
                r.corner
                    .map_or(" (whole view)".into(), |i| format!(", corner {i}")),
                esc(&r.reason)
            );
        }
        h.push_str("</ul></details>\n");
    }
    if !c.extrinsics.is_empty() {
        h.push_str("<h3>Extrinsics of this camera</h3>\n");
        extrinsics_table(h, &c.extrinsics);
    }
    skipped_list(h, &c.skipped);
    figures(h, plots);
    h.push_str("</section>\n");
}
