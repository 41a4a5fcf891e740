//! `sph view` on the real binary: the bind refusal, the server's status, commands and frames
//! (parameter changes applied and refused), a run replayed with its time slider, and the page in
//! a real headless Chromium: it loads, draws frames (the page acknowledges each), pause stops
//! them, resume restarts them, and its screenshot shows fluid (coloured pixels over the canvas,
//! where a blank canvas has none).
//!
//! The browser test needs Chromium (`SPH_CHROMIUM`, else `chromium` or `chromium-browser` on
//! PATH; Debian's `chromium`, which CI installs). Without it the test is reported as ignored, with
//! the reason, unless `SPH_REQUIRE_CHROMIUM` is set (CI sets it), which makes it a failure.
//! `SPH_VIEW_SCREENSHOT=PATH` keeps the browser's screenshot there.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use base64::Engine;
use serde_json::{json, Value};

/// Where the canvas starts in the page's screenshot: right of its 330 px panel (assets/view.html).
const CANVAS_LEFT: usize = 340;

/// The browser test's budget, start to end.
const BROWSER_BUDGET: Duration = Duration::from_secs(40);

fn scene(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments/scenes").join(name)
}

/// A `sph view` server, ended when dropped.
struct Server {
    child: Child,
    addr: String,
    /// Kept open: sph view's stdout.
    _stdout: BufReader<std::process::ChildStdout>,
}

impl Server {
    /// Starts `sph view ARGS --port 0` and reads the address it serves on.
    fn start(args: &[&str]) -> Server {
        let mut child = Command::new(env!("CARGO_BIN_EXE_sph"))
            .arg("view")
            .args(args)
            .args(["--port", "0"])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start sph view");
        let mut line = String::new();
        let mut stdout = BufReader::new(child.stdout.take().expect("stdout"));
        stdout.read_line(&mut line).expect("read sph view's stdout");
        let Some(url) = line.split_whitespace().find(|w| w.starts_with("http://")) else {
            let mut stderr = String::new();
            child.stderr.take().expect("stderr").read_to_string(&mut stderr).ok();
            let _ = child.kill();
            panic!("sph view printed no URL: {line:?}\n{stderr}");
        };
        let addr = url.trim_start_matches("http://").trim_end_matches('/').to_string();
        Server { child, addr, _stdout: stdout }
    }

    fn status(&self) -> Value {
        let (code, body) = http(&self.addr, "GET", "/api/status", &[], "");
        assert_eq!(code, 200, "{body}");
        serde_json::from_str(&body).expect("status JSON")
    }

    /// Sends a command; (accepted, message).
    fn command(&self, command: Value) -> (bool, String) {
        let (code, body) =
            http(&self.addr, "POST", "/api/command", &[("Content-Type", "application/json")], &command.to_string());
        let reply: Value = serde_json::from_str(&body).unwrap_or_else(|e| panic!("{e}: {body}"));
        assert_eq!(reply["ok"], code == 200, "{code} {body}");
        (code == 200, reply["message"].as_str().unwrap_or_default().to_string())
    }

    /// Polls the status until `done` holds for it (panics after `within`).
    fn wait_for(&self, within: Duration, what: &str, done: impl Fn(&Value) -> bool) -> Value {
        let start = Instant::now();
        loop {
            let status = self.status();
            if done(&status) {
                return status;
            }
            assert!(start.elapsed() < within, "{what} not within {within:?}; last status: {status}");
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// One HTTP/1.1 request (connection closed after it): (status code, body).
fn http(addr: &str, method: &str, path: &str, headers: &[(&str, &str)], body: &str) -> (u16, String) {
    let mut stream = TcpStream::connect(addr).unwrap_or_else(|e| panic!("connect {addr}: {e}"));
    stream.set_read_timeout(Some(Duration::from_secs(30))).expect("timeout");
    let host = headers.iter().find(|(k, _)| *k == "Host").map_or(addr, |(_, v)| v);
    let mut request =
        format!("{method} {path} HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\nContent-Length: {}\r\n", body.len());
    for (k, v) in headers.iter().filter(|(k, _)| *k != "Host") {
        request.push_str(&format!("{k}: {v}\r\n"));
    }
    request.push_str("\r\n");
    request.push_str(body);
    stream.write_all(request.as_bytes()).expect("send the request");
    // The head, then the body by its Content-Length (DevTools keeps the connection open).
    let mut reader = BufReader::new(stream);
    let mut head = Vec::new();
    loop {
        let mut line = String::new();
        reader.read_line(&mut line).expect("read the response");
        if line.trim().is_empty() {
            break;
        }
        head.push(line.trim().to_string());
    }
    let code = head.first().and_then(|l| l.split_whitespace().nth(1)).and_then(|c| c.parse().ok()).unwrap_or(0);
    let length = head.iter().find_map(|l| {
        let (name, value) = l.split_once(':')?;
        name.eq_ignore_ascii_case("content-length").then(|| value.trim().parse::<usize>().ok())?
    });
    let mut body = Vec::new();
    match length {
        Some(n) => {
            body.resize(n, 0);
            reader.read_exact(&mut body).expect("read the body");
        }
        None => {
            reader.read_to_end(&mut body).expect("read the body");
        }
    }
    (code, String::from_utf8_lossy(&body).into_owned())
}

/// A frame from the server's WebSocket (acknowledged as the page does): (particles, has speeds,
/// time, positions).
fn frame(
    socket: &mut tungstenite::WebSocket<tungstenite::stream::MaybeTlsStream<TcpStream>>,
) -> (usize, bool, f64, Vec<[f32; 3]>) {
    loop {
        if let tungstenite::Message::Binary(bytes) = socket.read().expect("a frame") {
            socket.send(tungstenite::Message::text(r#"{"drawn": true}"#)).expect("acknowledge");
            let word = |i: usize| u32::from_le_bytes(bytes[4 * i..4 * i + 4].try_into().unwrap()) as usize;
            let n = word(0);
            let time = f64::from_le_bytes(bytes[16..24].try_into().unwrap());
            let positions = bytemuck::pod_collect_to_vec::<u8, [f32; 3]>(&bytes[32..32 + 12 * n]);
            let speeds = word(1) == 1;
            assert_eq!(bytes.len(), 32 + 12 * n + if speeds { 4 * n } else { 0 });
            return (n, speeds, time, positions);
        }
    }
}

fn a_non_loopback_bind_is_refused() {
    let dam = scene("dam-break.kdl");
    let dam = dam.to_str().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_sph"))
        .args(["view", dam, "--port", "0", "--bind", "0.0.0.0"])
        .output()
        .expect("run sph view");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("not a loopback address") && stderr.contains("--allow-remote"), "{stderr}");
    // With the flag the address is tried (and TEST-NET-1, RFC 5737, is on no interface here).
    let out = Command::new(env!("CARGO_BIN_EXE_sph"))
        .args(["view", dam, "--port", "0", "--bind", "192.0.2.1", "--allow-remote"])
        .output()
        .expect("run sph view");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("cannot serve on 192.0.2.1") && !stderr.contains("loopback"), "{stderr}");
}

fn the_server_steps_pauses_and_changes_parameters() {
    let dam = scene("dam-break.kdl");
    let server = Server::start(&[dam.to_str().unwrap(), "--backend", "cpu", "--until", "100", "--paused"]);
    let status = server.status();
    assert_eq!((status["mode"].as_str(), status["particles"].as_u64()), (Some("live"), Some(3200)), "{status}");
    assert_eq!((status["state"].as_str(), status["step"].as_u64()), (Some("paused"), Some(0)), "{status}");
    let boxes = status["geometry"]["boxes"].as_array().expect("boxes");
    assert_eq!(boxes.len(), 1, "the tank: {status}");

    let ws_url = format!("ws://{}/ws", server.addr);
    let (mut socket, _) = tungstenite::connect(ws_url.as_str()).expect("WebSocket");
    let (n, speeds, time, positions) = frame(&mut socket);
    assert_eq!((n, speeds, time), (3200, true, 0.0));
    let inside = |p: &[f32; 3]| (0.0..=0.05715 + 1e-6).contains(&p[0]) && (0.0..=0.05715 + 1e-6).contains(&p[2]);
    assert!(positions.iter().all(inside), "the initial column");

    let (ok, message) = server.command(json!({"command": "step"}));
    assert!(ok, "{message}");
    let (_, _, time, _) = frame(&mut socket);
    assert!(time > 0.0, "the step's frame");
    assert_eq!(server.status()["step"], 1, "one step, then paused");

    let (ok, message) = server.command(json!({"command": "set", "path": "effects.viscosity.alpha", "value": "0.2"}));
    assert!(ok && message.contains("applied effects.viscosity.alpha=0.2"), "{message}");
    let status = server.status();
    let alpha =
        status["parameters"].as_array().unwrap().iter().find(|p| p["path"] == "effects.viscosity.alpha").cloned();
    assert_eq!(alpha.map(|p| p["value"].clone()), Some(json!("0.2")), "{status}");
    assert_eq!(status["applied"], json!(["effects.viscosity.alpha=0.2"]));
    assert_eq!(status["step"], 1, "a change keeps the state");

    let (ok, message) = server.command(json!({"command": "set", "path": "fluid.spacing", "value": "0.002286"}));
    assert!(!ok && message.contains("`fluid.spacing=0.002286`") && message.contains("fixed"), "{message}");
    let (ok, message) = server.command(json!({"command": "set", "path": "effects.viscosity.alpha", "value": "-1"}));
    assert!(!ok && message.contains("not applied") && message.contains("alpha"), "{message}");
    let (ok, message) = server.command(json!({"command": "seek", "frame": 3}));
    assert!(!ok && message.contains("replays"), "{message}");
    assert_eq!(server.status()["applied"], json!(["effects.viscosity.alpha=0.2"]), "refused changes are not applied");

    let (ok, message) = server.command(json!({"command": "resume"}));
    assert!(ok, "{message}");
    let running = server.wait_for(Duration::from_secs(20), "steps after resume", |s| s["step"].as_u64() > Some(5));
    assert_eq!(running["state"], "running");
    server.command(json!({"command": "pause"}));
    let paused = server.status()["step"].clone();
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(server.status()["step"], paused, "paused: no step");

    let (code, body) = http(&server.addr, "GET", "/api/status", &[("Host", "example.com:80")], "");
    assert!(code == 403 && body.contains("loopback"), "a foreign Host (DNS rebinding): {code} {body}");
    let (code, _) =
        http(&server.addr, "POST", "/api/command", &[("Content-Type", "text/plain")], r#"{"command":"resume"}"#);
    assert_eq!(code, 415, "a command that is not JSON (a cross-site form)");
    let origin = [("Origin", "http://example.com"), ("Content-Type", "application/json")];
    let (code, _) = http(&server.addr, "POST", "/api/command", &origin, r#"{"command":"resume"}"#);
    assert_eq!(code, 403, "a command from another site's page");
    let (code, page) = http(&server.addr, "GET", "/", &[], "");
    assert!(code == 200 && page.contains("<canvas") && !page.contains("src=\"http"), "the page, self-contained");
}

fn a_run_replays_with_the_time_slider() {
    let dir = tempfile::tempdir().expect("tempdir");
    let run = Command::new(env!("CARGO_BIN_EXE_sph"))
        .arg("run")
        .arg(scene("dam-break.kdl"))
        .args(["--backend", "cpu", "--until", "0.021", "--quiet", "--out"])
        .arg(dir.path())
        .output()
        .expect("run sph");
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let server = Server::start(&[dir.path().to_str().unwrap(), "--paused"]);
    let status = server.status();
    assert_eq!((status["mode"].as_str(), status["frame_count"].as_u64()), (Some("replay"), Some(3)), "{status}");
    assert!(status["parameters_note"].as_str().is_some_and(|n| n.contains("live view")), "{status}");
    let (mut socket, _) = tungstenite::connect(format!("ws://{}/ws", server.addr).as_str()).expect("WebSocket");
    let (n, speeds, time, _) = frame(&mut socket);
    assert_eq!((n, speeds, time), (3200, false, 0.0), "frame 0: positions only");
    let (ok, message) = server.command(json!({"command": "seek", "frame": 2}));
    assert!(ok, "{message}");
    let (_, _, time, positions) = frame(&mut socket);
    assert!((0.02..0.021).contains(&time), "frame 2 at t = {time}");
    assert!(positions.iter().any(|p| p[0] > 0.05715 + 1e-3), "the column has begun to spread at frame 2");
    assert_eq!(server.status()["frame"], 2);
    let (ok, message) = server.command(json!({"command": "seek", "frame": 3}));
    assert!(!ok && message.contains("no frame 3"), "{message}");
    let (ok, message) = server.command(json!({"command": "set", "path": "effects.gravity", "value": "0 0 0"}));
    assert!(!ok && message.contains("live view"), "{message}");
}

/// The first Chromium there is.
fn chromium() -> Option<PathBuf> {
    let candidates = std::env::var_os("SPH_CHROMIUM")
        .map(PathBuf::from)
        .into_iter()
        .chain(["chromium".into(), "chromium-browser".into()]);
    candidates.into_iter().find(|c| Command::new(c).arg("--version").output().is_ok_and(|o| o.status.success()))
}

/// A headless Chromium showing `url`, ended when dropped, and its DevTools address.
struct Browser {
    child: Child,
    devtools: String,
    _profile: tempfile::TempDir,
}

impl Browser {
    fn open(chromium: &Path, url: &str) -> Browser {
        let profile = tempfile::tempdir().expect("profile dir");
        let mut child = Command::new(chromium)
            .args([
                "--headless=new",
                "--no-sandbox",
                "--no-first-run",
                "--disable-gpu-sandbox",
                "--use-angle=swiftshader",
                "--enable-unsafe-swiftshader",
                "--window-size=1200,800",
                "--remote-debugging-port=0",
            ])
            .arg(format!("--user-data-dir={}", profile.path().display()))
            .arg(url)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start chromium");
        let stderr = BufReader::new(child.stderr.take().expect("stderr"));
        let mut seen = Vec::new();
        let mut devtools = None;
        for line in stderr.lines().map_while(Result::ok) {
            if let Some(at) = line.find("ws://") {
                devtools = Some(line[at + 5..].split('/').next().unwrap_or("").to_string());
                break;
            }
            seen.push(line);
        }
        let Some(devtools) = devtools else {
            let _ = child.kill();
            panic!("chromium gave no DevTools address:\n{}", seen.join("\n"));
        };
        Browser { child, devtools, _profile: profile }
    }

    /// A PNG of the page, by the DevTools protocol's Page.captureScreenshot.
    fn screenshot(&self) -> Vec<u8> {
        let (code, body) = http(&self.devtools, "GET", "/json/list", &[], "");
        assert_eq!(code, 200, "{body}");
        let targets: Vec<Value> = serde_json::from_str(&body).expect("DevTools targets");
        let page = targets.iter().find(|t| t["type"] == "page").unwrap_or_else(|| panic!("no page in {body}"));
        let url = page["webSocketDebuggerUrl"].as_str().expect("the page's DevTools socket");
        let (mut socket, _) = tungstenite::connect(url).expect("DevTools WebSocket");
        let request = json!({"id": 1, "method": "Page.captureScreenshot", "params": {"format": "png"}});
        socket.send(tungstenite::Message::text(request.to_string())).expect("send");
        loop {
            if let tungstenite::Message::Text(text) = socket.read().expect("DevTools answer") {
                let answer: Value = serde_json::from_str(text.as_str()).expect("JSON");
                if answer["id"] == 1 {
                    let data = answer["result"]["data"].as_str().unwrap_or_else(|| panic!("no screenshot: {answer}"));
                    return base64::engine::general_purpose::STANDARD.decode(data).expect("base64");
                }
            }
        }
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The share of coloured pixels (max - min channel > 40 of 255: the speed ramp, never the grey
/// page, walls or background) in the canvas part of the image (right of the page's 330 px
/// panel and its border), and the image's width and height.
fn coloured_share(png_bytes: &[u8]) -> (f64, u32, u32) {
    let decoder = png::Decoder::new(std::io::Cursor::new(png_bytes));
    let mut reader = decoder.read_info().expect("PNG");
    let mut pixels = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut pixels).expect("PNG frame");
    let channels = info.color_type.samples();
    let (w, h) = (info.width as usize, info.height as usize);
    let (mut coloured, mut all) = (0u64, 0u64);
    for y in 0..h {
        for x in CANVAS_LEFT..w {
            let p = &pixels[(y * w + x) * channels..][..3];
            let spread = p.iter().max().unwrap() - p.iter().min().unwrap();
            coloured += u64::from(spread > 40);
            all += 1;
        }
    }
    (coloured as f64 / all as f64, info.width, info.height)
}

fn the_page_draws_the_fluid_in_headless_chromium(chromium: &Path) {
    let start = Instant::now();
    let dam = scene("dam-break.kdl");
    let server = Server::start(&[dam.to_str().unwrap(), "--backend", "cpu", "--until", "100"]);
    let browser = Browser::open(chromium, &format!("http://{}/", server.addr));
    let drawn = |s: &Value| s["frames_drawn"].as_u64().unwrap_or(0);
    let loaded = server.wait_for(Duration::from_secs(20), "the page drawing frames", |s| {
        assert!(s["page_error"].is_null(), "the page reports: {}", s["page_error"]);
        drawn(s) >= 5
    });
    let later =
        server.wait_for(Duration::from_secs(10), "the frame counter advancing", |s| drawn(s) >= drawn(&loaded) + 5);
    assert!(later["step"].as_u64() > loaded["step"].as_u64(), "{later}");

    let (ok, message) = server.command(json!({"command": "pause"}));
    assert!(ok, "{message}");
    std::thread::sleep(Duration::from_millis(500));
    let paused = server.status();
    std::thread::sleep(Duration::from_millis(1000));
    let still = server.status();
    assert_eq!((drawn(&still), &still["step"]), (drawn(&paused), &paused["step"]), "paused, yet frames came");
    assert_eq!(still["state"], "paused");

    let shot = browser.screenshot();
    if let Some(path) = std::env::var_os("SPH_VIEW_SCREENSHOT") {
        std::fs::write(&path, &shot).expect("keep the screenshot");
    }
    let (share, w, h) = coloured_share(&shot);
    assert!(w as usize > CANVAS_LEFT + 400 && h > 400, "the page's viewport: {w} x {h}");
    assert!(share > 0.01, "the screenshot shows no fluid: {:.4} % of the canvas coloured", 100.0 * share);

    let (ok, message) = server.command(json!({"command": "resume"}));
    assert!(ok, "{message}");
    server.wait_for(Duration::from_secs(10), "frames after resume", |s| drawn(s) > drawn(&still) + 2);
    println!(
        "chromium drew {} frames; {:.2} % of the canvas shows fluid; {:.1} s",
        drawn(&server.status()),
        100.0 * share,
        start.elapsed().as_secs_f64()
    );
    assert!(start.elapsed() < BROWSER_BUDGET, "the browser test took {:?}", start.elapsed());
}

fn main() {
    let args = libtest_mimic::Arguments::from_args();
    let browser = chromium();
    if browser.is_none() {
        if std::env::var_os("SPH_REQUIRE_CHROMIUM").is_some() {
            panic!("SPH_REQUIRE_CHROMIUM is set but no Chromium was found (SPH_CHROMIUM, chromium, chromium-browser)");
        }
        eprintln!("view: the browser test is ignored: no Chromium; set SPH_REQUIRE_CHROMIUM=1 to make this a failure");
    }
    let missing = browser.is_none();
    let trial = |name: &'static str, test: fn()| {
        libtest_mimic::Trial::test(name, move || {
            test();
            Ok(())
        })
    };
    let trials = vec![
        trial("a_non_loopback_bind_is_refused", a_non_loopback_bind_is_refused),
        trial("the_server_steps_pauses_and_changes_parameters", the_server_steps_pauses_and_changes_parameters),
        trial("a_run_replays_with_the_time_slider", a_run_replays_with_the_time_slider),
        libtest_mimic::Trial::test("the_page_draws_the_fluid_in_headless_chromium", move || {
            the_page_draws_the_fluid_in_headless_chromium(&browser.expect("ignored without chromium"));
            Ok(())
        })
        .with_ignored_flag(missing),
    ];
    libtest_mimic::run(&args, trials).exit();
}
