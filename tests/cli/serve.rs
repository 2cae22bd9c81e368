//! `roep serve` in a real browser: Debian's headless Chromium, driven over the DevTools
//! protocol, loads the page, asks Table A.1 scenario 2's question, waits for the answer and for
//! a camera image with real pixels, times the views, opens a recorded trace and steps through
//! it, runs an evaluation, and checks that bad input gets a message while the server lives on.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use serde_json::{json, Value};

use super::support::{ok, roep, tmp};

/// A child process, started in a process group of its own, ended with everything it started
/// when the test ends, however it ends: Debian's `chromium-headless-shell` is a shell script
/// that runs the browser as its child, and the browser starts helpers of its own.
struct Killed(Child);

impl Killed {
    fn spawn(mut command: Command) -> Killed {
        use std::os::unix::process::CommandExt;
        Killed(command.process_group(0).spawn().unwrap_or_else(|e| panic!("{command:?}: {e}")))
    }
}

impl Drop for Killed {
    fn drop(&mut self) {
        // SAFETY: kill has no preconditions; the group is the child's own (process_group(0)).
        unsafe { libc::kill(-(self.0.id() as libc::pid_t), libc::SIGKILL) };
        self.0.wait().ok();
    }
}

/// Debian's Chromium: the headless shell, or the full browser.
fn chromium() -> PathBuf {
    for name in ["chromium-headless-shell", "chromium"] {
        for dir in std::env::var_os("PATH").map(|p| std::env::split_paths(&p).collect::<Vec<_>>()).unwrap_or_default() {
            let p = dir.join(name);
            if p.is_file() {
                return p;
            }
        }
    }
    panic!("no Chromium found (chromium-headless-shell or chromium on PATH): run scripts/setup.sh, which installs Debian's chromium-headless-shell for this test");
}

/// The first line of `lines` that `pick` accepts, within `within`; the rest keep draining
/// into `log` so the child never blocks on a full pipe.
fn first_line(out: impl Read + Send + 'static, log: PathBuf, within: Duration, pick: fn(&str) -> Option<String>) -> String {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let mut log = std::fs::File::create(log).ok();
        let mut sent = false;
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            if let Some(l) = log.as_mut() {
                writeln!(l, "{line}").ok();
            }
            if !sent {
                if let Some(v) = pick(&line) {
                    tx.send(v).ok();
                    sent = true;
                }
            }
        }
    });
    rx.recv_timeout(within).unwrap_or_else(|_| panic!("no expected line within {within:?}"))
}

/// A DevTools client: one WebSocket to the browser, commands to one page's session.
struct Cdp {
    ws: tungstenite::WebSocket<tungstenite::stream::MaybeTlsStream<TcpStream>>,
    next: u64,
    session: Option<String>,
}

impl Cdp {
    fn connect(url: &str) -> Cdp {
        let (ws, _) = tungstenite::connect(url).expect("the DevTools WebSocket opens");
        if let tungstenite::stream::MaybeTlsStream::Plain(s) = ws.get_ref() {
            s.set_read_timeout(Some(Duration::from_secs(60))).unwrap();
        }
        Cdp { ws, next: 1, session: None }
    }

    fn call(&mut self, method: &str, params: Value) -> Value {
        let id = self.next;
        self.next += 1;
        let mut msg = json!({ "id": id, "method": method, "params": params });
        if let Some(s) = &self.session {
            msg["sessionId"] = json!(s);
        }
        self.ws.send(tungstenite::Message::text(msg.to_string())).expect("a DevTools command is sent");
        loop {
            let m = self.ws.read().unwrap_or_else(|e| panic!("{method}: no answer from Chromium ({e})"));
            let tungstenite::Message::Text(t) = m else { continue };
            let v: Value = serde_json::from_str(t.as_str()).expect("DevTools speaks JSON");
            if v["id"] == json!(id) {
                assert!(v.get("error").is_none(), "{method}: {}", v["error"]);
                return v["result"].clone();
            }
        }
    }

    /// Evaluates `expr` in the page (promises awaited) and returns its value.
    fn eval(&mut self, expr: &str) -> Value {
        let r = self.call("Runtime.evaluate", json!({ "expression": expr, "awaitPromise": true, "returnByValue": true }));
        if let Some(e) = r.get("exceptionDetails") {
            panic!("{expr}: {}", e["exception"]["description"].as_str().unwrap_or(&e.to_string()));
        }
        r["result"]["value"].clone()
    }

    /// Polls `expr` until it gives something other than null or false.
    fn wait_for(&mut self, what: &str, expr: &str, within: Duration) -> Value {
        let start = Instant::now();
        loop {
            let v = self.eval(expr);
            if !v.is_null() && v != json!(false) {
                return v;
            }
            if start.elapsed() > within {
                let message =
                    self.eval("document.getElementById('message').hidden ? '' : document.getElementById('message-text').textContent");
                let answer = self.eval("document.getElementById('answer').textContent");
                panic!("waited {within:?} for {what}; the page says: {message} | answer box: {answer}");
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// A real mouse click in the middle of the element `selector`.
    fn click(&mut self, selector: &str) {
        let r = self.eval(&format!(
            "(() => {{ const e = document.querySelector({selector:?}); e.scrollIntoView({{block: 'center'}}); const r = e.getBoundingClientRect(); return [r.x + r.width / 2, r.y + r.height / 2]; }})()"
        ));
        let (x, y) = (r[0].as_f64().unwrap(), r[1].as_f64().unwrap());
        for kind in ["mousePressed", "mouseReleased"] {
            self.call("Input.dispatchMouseEvent", json!({ "type": kind, "x": x, "y": y, "button": "left", "clickCount": 1 }));
        }
    }

    /// Types `text` into the input `id`, replacing what it held.
    fn type_into(&mut self, id: &str, text: &str) {
        self.eval(&format!("(() => {{ const q = document.getElementById({id:?}); q.focus(); q.value = ''; }})()"));
        self.call("Input.insertText", json!({ "text": text }));
    }

    /// The page as it looks now, as a PNG, also written to `path`.
    fn screenshot(&mut self, path: &Path) -> Vec<u8> {
        let shot = self.call("Page.captureScreenshot", json!({ "format": "png" }));
        let png = base64_decode(shot["data"].as_str().unwrap());
        assert!(png.starts_with(b"\x89PNG"), "a PNG screenshot");
        std::fs::write(path, &png).unwrap();
        png
    }

    fn set_select(&mut self, id: &str, value: &str) {
        let got = self.eval(&format!(
            "(() => {{ const s = document.getElementById({id:?}); s.value = {value:?}; s.dispatchEvent(new Event('change')); return s.value; }})()"
        ));
        assert_eq!(got, json!(value), "#{id} offers {value}");
    }
}

/// One HTTP request on loopback; the status and the body.
fn http(addr: SocketAddr, head: &str, body: &[u8]) -> (u16, String) {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
    s.write_all(format!("{head}\r\nHost: {addr}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n", body.len()).as_bytes()).unwrap();
    // The server may answer before it has read a body it refuses.
    s.write_all(body).ok();
    let mut out = Vec::new();
    s.read_to_end(&mut out).ok();
    let text = String::from_utf8_lossy(&out).into_owned();
    let status = text.split_whitespace().nth(1).and_then(|c| c.parse().ok()).unwrap_or(0);
    (status, text.split_once("\r\n\r\n").map(|(_, b)| b.to_string()).unwrap_or_default())
}

fn base64_decode(s: &str) -> Vec<u8> {
    let val = |c: u8| match c {
        b'A'..=b'Z' => c - b'A',
        b'a'..=b'z' => c - b'a' + 26,
        b'0'..=b'9' => c - b'0' + 52,
        b'+' => 62,
        b'/' => 63,
        _ => panic!("not base64: {c}"),
    };
    let bytes: Vec<u8> = s.bytes().filter(|&c| c != b'=' && !c.is_ascii_whitespace()).map(val).collect();
    bytes
        .chunks(4)
        .flat_map(|c| {
            let n = c.iter().enumerate().fold(0u32, |n, (i, &v)| n | (v as u32) << (18 - 6 * i));
            let b = [(n >> 16) as u8, (n >> 8) as u8, n as u8];
            b.into_iter().take(c.len() - 1)
        })
        .collect()
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The action name of decision `k` of the first record of a traces file.
fn recorded_action(traces: &Path, k: usize) -> (usize, String) {
    let first = std::fs::read_to_string(traces).unwrap().lines().next().unwrap().to_string();
    let v: Value = serde_json::from_str(&first).unwrap();
    let steps = v["trace"]["steps"].as_array().unwrap();
    let d = &steps[k]["output"]["decision"];
    let action = match (d.get("rotate"), d.get("answer")) {
        (Some(dir), _) => format!("rotate_{}", dir.as_str().unwrap()),
        (_, Some(_)) => "stop_and_predict".to_string(),
        _ => panic!("a decision: {d}"),
    };
    (steps.len(), action)
}

#[test]
fn the_page_answers_in_a_real_browser_and_steps_through_a_recorded_trace() {
    let started = Instant::now();
    let dir = tmp("serve", "browser");
    std::fs::create_dir_all(&dir).unwrap();
    let traces = dir.join("traces");
    std::fs::create_dir_all(&traces).unwrap();
    // A trace recorded by the CLI, and a file that is no trace at all.
    let recorded = traces.join("recorded.jsonl");
    ok(&roep(&[
        "eval",
        "--policy",
        "ideal",
        "--detector",
        "gt",
        "--level",
        "L3",
        "--episodes",
        "2",
        "--quiet",
        "--traces",
        recorded.to_str().unwrap(),
    ]));
    let (decisions, second_action) = recorded_action(&recorded, 1);
    assert!(decisions >= 2, "an L3 scene makes the ideal policy look again");
    std::fs::write(traces.join("broken.jsonl"), "{\"not\": \"a trace\"}\n").unwrap();

    let mut server = Command::new(env!("CARGO_BIN_EXE_roep"));
    server
        .args(["serve", "--bind", "127.0.0.1:0", "--policy", "ideal", "--detector", "gt", "--max-clients", "8"])
        .arg("--traces")
        .arg(&traces)
        .arg("--views")
        .arg(dir.join("views"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("XDG_RUNTIME_DIR", std::env::temp_dir())
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(dir.join("serve.err")).unwrap());
    let mut server = Killed::spawn(server);
    let stdout = server.0.stdout.take().unwrap();
    let url = first_line(stdout, dir.join("serve.out"), Duration::from_secs(60), |l| {
        l.split("listening on ").nth(1).and_then(|r| r.split_whitespace().next()).map(str::to_string)
    });
    let addr: SocketAddr = url.trim_start_matches("http://").trim_end_matches('/').parse().expect("the printed address");
    assert!(addr.ip().is_loopback() && addr.port() != 0, "{url}");

    let mut browser = Command::new(chromium());
    browser.args([
        "--headless",
        "--remote-debugging-port=0",
        "--no-first-run",
        "--disable-gpu",
        // This machine has no network: without these Chromium keeps dialling out at start.
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--window-size=1400,1000",
    ]);
    browser.arg(format!("--user-data-dir={}", dir.join("chromium").display()));
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } == 0 {
        // Chromium refuses to start its sandbox as root (CI and these machines run as root).
        browser.arg("--no-sandbox");
    }
    browser.arg("about:blank").stdout(Stdio::null()).stderr(Stdio::piped());
    let mut browser = Killed::spawn(browser);
    let stderr = browser.0.stderr.take().unwrap();
    let ws = first_line(stderr, dir.join("chromium.err"), Duration::from_secs(60), |l| {
        l.split("DevTools listening on ").nth(1).map(|s| s.trim().to_string())
    });
    let mut cdp = Cdp::connect(&ws);
    let target = cdp.call("Target.createTarget", json!({ "url": "about:blank" }))["targetId"].clone();
    let session =
        cdp.call("Target.attachToTarget", json!({ "targetId": target, "flatten": true }))["sessionId"].as_str().unwrap().to_string();
    cdp.session = Some(session);
    cdp.call("Page.enable", json!({}));
    cdp.call("Emulation.setDeviceMetricsOverride", json!({ "width": 1400, "height": 1000, "deviceScaleFactor": 1, "mobile": false }));

    // The page, the scenario, the question.
    cdp.call("Page.navigate", json!({ "url": url }));
    cdp.wait_for(
        "the page to start",
        "window.roep && roep.ready && document.getElementById('scenario').options.length > 1",
        Duration::from_secs(30),
    );
    assert_eq!(cdp.eval("document.getElementById('policy').value"), json!("ideal"), "the page starts with the flags' choices");
    assert_eq!(cdp.eval("document.getElementById('detector').value"), json!("gt"));
    cdp.set_select("scenario", "table_a1_2.toml");
    cdp.wait_for("the scenario's table", "document.getElementById('topdown').innerHTML.includes('>eraser<')", Duration::from_secs(30));
    cdp.type_into("question", "Is there an eraser on the table?");
    cdp.click("#ask");
    let answer = cdp.wait_for(
        "the answer",
        "(() => { const a = document.getElementById('answer'); return a.dataset.status === 'failed' ? 'failed: ' + a.textContent : a.dataset.answer || null; })()",
        Duration::from_secs(240),
    );
    assert_eq!(answer, json!("yes"), "the eraser hides behind the laptop; the robot looks and finds it");
    let text = cdp.eval("document.getElementById('answer').textContent");
    assert!(text.as_str().unwrap().contains("correct; the truth is yes"), "{text}");
    let first_views = cdp.eval("document.querySelectorAll('#steps li').length").as_u64().unwrap();
    assert!(first_views >= 2, "a decision per view");
    assert!(cdp.eval("document.getElementById('topdown').innerHTML.includes('<polyline')").as_bool().unwrap(), "the path is drawn");

    // Real pixels from the renderer, read back from the camera's canvas and counted (the boxes
    // are drawn over it, apart).
    let pixels = cdp.wait_for(
        "a rendered camera image",
        "(() => { const c = document.getElementById('view'); if (c.dataset.k === undefined) return null; \
         const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data; \
         let lo = 255, hi = 0; const colours = new Set(); \
         for (let i = 0; i < d.length; i += 4) { const l = (3 * d[i] + 6 * d[i + 1] + d[i + 2]) / 10; lo = Math.min(lo, l); hi = Math.max(hi, l); colours.add((d[i] << 16) | (d[i + 1] << 8) | d[i + 2]); } \
         return { w: c.width, h: c.height, spread: hi - lo, colours: colours.size, boxes: document.querySelectorAll('#boxes rect').length }; })()",
        Duration::from_secs(30),
    );
    assert_eq!((pixels["w"].as_u64(), pixels["h"].as_u64()), (Some(256), Some(256)), "{pixels}");
    assert!(pixels["spread"].as_f64().unwrap() > 60.0 && pixels["colours"].as_u64().unwrap() > 200, "a blank view: {pixels}");
    assert!(pixels["boxes"].as_u64().unwrap() >= 1, "the detector's boxes are drawn over the view: {pixels}");

    // The screenshot the README shows: the answered episode (`ROEP_SCREENSHOT=docs/viewer.png`
    // writes it there too).
    let png = cdp.screenshot(&dir.join("viewer.png"));
    if let Some(p) = std::env::var_os("ROEP_SCREENSHOT") {
        std::fs::write(&p, &png).unwrap();
    }

    // How long a view takes to reach the page, from the server publishing it: until its PNG is
    // in the page (streamed inside its event) and until it is decoded and drawn on the camera's
    // canvas (the browser's work, while the robot renders its next view on the same cores);
    // and fetch plus decode of a kept view, 30 times. A second question, by the exhaustive
    // policy, looks from all seven poses.
    cdp.set_select("policy", "exhaustive");
    cdp.set_select("motion", "teleport");
    cdp.click("#ask");
    cdp.wait_for(
        "the second answer",
        "roep.episode && roep.episode.id === 2 && roep.episode.status === 'answered'",
        Duration::from_secs(240),
    );
    // A view is timed once the browser has decoded and drawn it, which may come after the
    // episode's last event: wait for all of them (the first episode's, then seven).
    let all_views = first_views + 7;
    cdp.wait_for("every view drawn", &format!("roep.viewTimings.length >= {all_views}"), Duration::from_secs(30));
    let timings = cdp.eval("roep.viewTimings");
    let of = |key: &str| -> Vec<f64> { timings.as_array().unwrap().iter().map(|t| t[key].as_f64().unwrap()).collect() };
    let (mut streamed, mut drawn) = (of("bytes"), of("drawn"));
    assert_eq!(streamed.len() as u64, all_views, "{first_views} views, then seven: {timings}");
    assert!(timings.as_array().unwrap().iter().all(|t| t["inline"] == json!(true)), "live views come inside their events");
    let mut fetched: Vec<f64> = serde_json::from_value(cdp.eval("roep.benchView(30)")).unwrap();
    let (streamed_median, drawn_median, fetch_median) = (median(&mut streamed), median(&mut drawn), median(&mut fetched));
    println!(
        "view latency on loopback, 256x256 PNG: published -> in the page median {streamed_median:.1} ms, -> drawn median {drawn_median:.1} ms over {} views (streamed {streamed:?}, drawn {drawn:?}); fetch + decode of a kept view median {fetch_median:.1} ms over {} (max {:.1})",
        streamed.len(),
        fetched.len(),
        fetched.last().unwrap()
    );
    assert!(
        streamed_median < 50.0 && fetch_median < 50.0,
        "a view takes {streamed_median:.1} ms (streamed) or {fetch_median:.1} ms (fetched) to reach the page"
    );

    // A question the robot cannot answer: a message, no episode.
    cdp.type_into("question", "What colour is the mug?");
    cdp.click("#ask");
    let said = cdp.wait_for(
        "the refusal",
        "document.getElementById('message').hidden ? null : document.getElementById('message-text').textContent",
        Duration::from_secs(10),
    );
    assert!(said.as_str().unwrap().contains("I can only answer whether an object is on the table"), "{said}");

    // A second tab on an unknown scenario: a message, and the episode the first tab watched.
    // Targets are the browser's to make: these commands go without a page's session.
    let first_session = cdp.session.take();
    let second = cdp.call("Target.createTarget", json!({ "url": format!("{url}?scenario=nope.toml") }))["targetId"].clone();
    let session =
        cdp.call("Target.attachToTarget", json!({ "targetId": second, "flatten": true }))["sessionId"].as_str().unwrap().to_string();
    cdp.session = Some(session);
    let said = cdp.wait_for(
        "the unknown scenario's message",
        "window.roep && roep.ready && !document.getElementById('message').hidden && document.getElementById('message-text').textContent",
        Duration::from_secs(30),
    );
    assert!(said.as_str().unwrap().contains("unknown scenario `nope.toml`"), "{said}");
    cdp.wait_for("the episode so far in a late tab", "document.getElementById('answer').dataset.answer === 'yes'", Duration::from_secs(30));
    cdp.session = None;
    cdp.call("Target.closeTarget", json!({ "targetId": second }));
    cdp.session = first_session;

    // Bodies over 64 KB are refused; the server lives on.
    let (status, body) = http(addr, "POST /api/ask HTTP/1.1\r\nContent-Type: application/json", &vec![b' '; 70_000]);
    assert_eq!(status, 413, "{body}");
    assert!(body.contains("64 KB"), "{body}");
    let (status, _) = http(addr, "GET /api/options HTTP/1.1", b"");
    assert_eq!(status, 200);

    // The trace viewer: a malformed file gets a message; the recorded one opens at its first
    // decision and steps to its second.
    cdp.click("nav button[data-tab=traces]");
    cdp.wait_for(
        "the traces files",
        "[...document.getElementById('trace-file').options].some(o => o.value === 'recorded.jsonl')",
        Duration::from_secs(10),
    );
    cdp.set_select("trace-file", "broken.jsonl");
    cdp.click("#trace-open");
    let note = cdp.wait_for(
        "the malformed file's message",
        "(() => { const t = document.getElementById('trace-note').textContent; return t.includes('line 1') ? t : null; })()",
        Duration::from_secs(10),
    );
    assert!(note.as_str().unwrap().contains("not a trace record"), "{note}");
    cdp.set_select("trace-file", "recorded.jsonl");
    cdp.click("#trace-open");
    cdp.wait_for("the first decision", "document.getElementById('trace-decision').dataset.step === '1'", Duration::from_secs(10));
    cdp.click("#step-next");
    let shown = cdp.wait_for(
        "the second decision",
        "(() => { const d = document.getElementById('trace-decision'); return d.dataset.step === '2' ? d.dataset.action : null; })()",
        Duration::from_secs(10),
    );
    assert_eq!(shown, json!(second_action), "the second decision as the file records it");
    assert!(cdp.eval("document.getElementById('trace-topdown').innerHTML.includes('<polyline')").as_bool().unwrap());
    cdp.screenshot(&dir.join("traces.png"));

    // An evaluation from the page: progress, the per-level table and the chart.
    cdp.click("nav button[data-tab=eval]");
    cdp.set_select("eval-detector", "gt");
    cdp.type_into("eval-policy", "passive,ideal");
    cdp.type_into("eval-level", "L1,L3");
    cdp.type_into("eval-episodes", "25");
    cdp.click("#eval-start");
    let status = cdp.wait_for(
        "the evaluation",
        "(() => { const s = document.getElementById('eval-status').dataset.status; return s === 'running' || !s ? null : document.getElementById('eval-status').textContent; })()",
        Duration::from_secs(120),
    );
    assert!(status.as_str().unwrap().starts_with("done: 100/100"), "{status}");
    let table = cdp.eval("document.getElementById('eval-table').textContent");
    assert!(table.as_str().unwrap().contains("L3-2-occ") && table.as_str().unwrap().contains('%'), "{table}");
    assert_eq!(cdp.eval("document.querySelectorAll('#eval-chart rect.bar').length"), json!(4), "two policies on two levels");
    cdp.screenshot(&dir.join("eval.png"));

    let (status, _) = http(addr, "GET /api/episode HTTP/1.1", b"");
    assert_eq!(status, 200, "the server is alive after it all");
    assert!(server.0.try_wait().unwrap().is_none(), "roep serve still runs");
    println!("browser test wall time {:.1} s", started.elapsed().as_secs_f64());
}
