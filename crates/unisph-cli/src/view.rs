//! `unisph view OUT`: a self-contained page (`OUT/view.html`) that plays a run's frames with
//! WebGL: orbit camera, timeline with play/pause, colour by attribute, point size, the run's
//! metadata. The frames are in the page (base64 float32), so it opens without a server or a
//! network.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use crate::BAD_INPUT;

const PAGE: &str = include_str!("view.html");

pub struct Options {
    pub output: PathBuf,
    /// Every k-th frame only.
    pub every: usize,
    /// Serve the page on localhost at this port, until stopped.
    pub serve: Option<u16>,
}

fn fail(msg: impl std::fmt::Display) -> ExitCode {
    eprintln!("error: {msg}");
    ExitCode::from(BAD_INPUT)
}

fn b64(v: &[f32]) -> String {
    let bytes: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
    unisph_io::base64(&bytes)
}

/// The page for the VTU frames of `dir`.
pub fn page(dir: &Path, every: usize) -> Result<String, String> {
    let files = crate::render::frame_files(dir)
        .ok()
        .filter(|f| !f.is_empty())
        .ok_or_else(|| format!("{}: no VTU frames in {}/vtu", dir.display(), dir.display()))?;
    let scene_text = std::fs::read_to_string(dir.join("scene.json")).unwrap_or_default();
    let scene: serde_json::Value = serde_json::from_str(&scene_text).unwrap_or_default();
    let radius = scene
        .pointer("/simulation/particle_radius")
        .and_then(|r| r.as_f64())
        .unwrap_or(0.01);
    let frame_rate = scene
        .pointer("/simulation/frame_rate")
        .and_then(|r| r.as_f64())
        .unwrap_or(30.0);
    let name = files[0]
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .and_then(|s| s.rsplit_once('_').map(|(n, _)| n.to_owned()))
        .unwrap_or_else(|| "run".into());
    let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    let mut ranges: std::collections::BTreeMap<String, (f32, f32)> = Default::default();
    let mut frames = Vec::new();
    let mut names: Vec<String> = Vec::new();
    for f in files.iter().step_by(every.max(1)) {
        let frame = unisph_io::read_vtu(f).map_err(|e| e.to_string())?;
        for p in &frame.points {
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        let mut values = serde_json::Map::new();
        for a in &frame.arrays {
            let per: Vec<f32> = match a.components {
                1 => a.values.clone(),
                c => a
                    .values
                    .chunks_exact(c)
                    .map(|v| v.iter().map(|x| x * x).sum::<f32>().sqrt())
                    .collect(),
            };
            let r = ranges
                .entry(a.name.clone())
                .or_insert((f32::INFINITY, f32::NEG_INFINITY));
            for &x in per.iter().filter(|x| x.is_finite()) {
                *r = (r.0.min(x), r.1.max(x));
            }
            if !names.contains(&a.name) {
                names.push(a.name.clone());
            }
            values.insert(a.name.clone(), b64(&per).into());
        }
        let points: Vec<f32> = frame.points.iter().flatten().copied().collect();
        frames.push(serde_json::json!({
            "time": frame.time,
            "points": b64(&points),
            "values": values,
        }));
    }
    if !lo[0].is_finite() {
        (lo, hi) = ([-1.0; 3], [1.0; 3]);
    }
    let units: serde_json::Map<String, serde_json::Value> = names
        .iter()
        .filter_map(|n| {
            let f = unisph::methods::fields()
                .into_iter()
                .find(|f| f.name == n)?;
            Some((n.clone(), f.unit.into()))
        })
        .collect();
    let ranges: serde_json::Map<String, serde_json::Value> = ranges
        .into_iter()
        .filter(|(_, r)| r.0 <= r.1)
        .map(|(n, r)| (n, serde_json::json!([r.0, r.1])))
        .collect();
    // The scene's metadata: its pressure solver and materials with their methods.
    let method = |v: &serde_json::Value| v.get("method").and_then(|m| m.as_str()).map(String::from);
    let materials: Vec<String> = scene["materials"]
        .as_object()
        .into_iter()
        .flatten()
        .map(|(name, m)| {
            let methods: Vec<String> = m
                .as_object()
                .into_iter()
                .flatten()
                .filter_map(|(_, v)| method(v))
                .collect();
            match methods.is_empty() {
                true => name.clone(),
                false => format!("{name} ({})", methods.join(", ")),
            }
        })
        .collect();
    let pressure = method(&scene["simulation"]["pressure"]).unwrap_or_else(|| "dfsph".into());
    let data = serde_json::json!({
        "scene": format!("{pressure}; {}; r = {radius} m", materials.join(", ")),
        "name": name,
        "radius": radius,
        "frameRate": frame_rate,
        "bounds": [lo, hi],
        "attributes": names,
        "units": units,
        "ranges": ranges,
        "frames": frames,
    });
    // Nothing in the data may close the script element that holds it.
    let text = data.to_string().replace("</", "<\\/");
    let title = name.replace('&', "&amp;").replace('<', "&lt;");
    Ok(PAGE
        .replacen("__TITLE__", &title, 1)
        .replacen("__DATA__", &text, 1))
}

pub fn view(opts: &Options) -> ExitCode {
    if opts.every == 0 {
        return fail("--every: expected a positive number of frames");
    }
    let html = match page(&opts.output, opts.every) {
        Ok(h) => h,
        Err(e) => return fail(e),
    };
    let path = opts.output.join("view.html");
    if let Err(e) = unisph_io::write_atomic(&path, html.as_bytes()) {
        return fail(format!("{}: cannot write the page: {e}", path.display()));
    }
    println!(
        "{} ({:.1} MiB): open it in a browser; no server or network needed",
        path.display(),
        html.len() as f64 / 1048576.0
    );
    match opts.serve {
        Some(port) => serve(port, &html),
        None => ExitCode::SUCCESS,
    }
}

/// Serve `html` at http://127.0.0.1:`port`/ until the process is stopped.
fn serve(port: u16, html: &str) -> ExitCode {
    use std::io::{Read, Write};
    let listener = match std::net::TcpListener::bind(("127.0.0.1", port)) {
        Ok(l) => l,
        Err(e) => return fail(format!("--serve {port}: {e}")),
    };
    println!("serving it at http://127.0.0.1:{port}/ (Ctrl-C stops)");
    let head = format!(
        "HTTP/1.1 200 OK\r\nContent-Type: text/html; charset=utf-8\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
        html.len()
    );
    for stream in listener.incoming() {
        let Ok(mut stream) = stream else { continue };
        // The request itself does not matter: every path gets the page.
        let mut buf = [0u8; 4096];
        let _ = stream.read(&mut buf);
        let _ = stream
            .write_all(head.as_bytes())
            .and_then(|_| stream.write_all(html.as_bytes()));
    }
    ExitCode::SUCCESS
}
