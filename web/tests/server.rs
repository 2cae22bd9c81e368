//! The server over real sockets, with ray-cast ground truth lent as its agents: a question
//! streamed to event-stream watchers, a second question refused while the robot is busy, bad
//! input answered with messages, bounded watchers, and an evaluation whose traces the viewer
//! then opens.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::PathBuf;
use std::sync::{mpsc, Arc, Mutex};
use std::time::{Duration, Instant};

use roep_agent::perception::Perception;
use roep_agent::policy::{BuildContext, PolicySpec};
use roep_sim::Catalog;
use roep_web::{Agents, Choice, ChoiceNames, Limits, Motion, Purpose, Senses, ServeConfig, Server};
use serde_json::{json, Value};

/// Rule policies on ray-cast ground truth; the first episode waits for `gate` to open.
struct RayCast {
    gate: Mutex<Option<mpsc::Receiver<()>>>,
}

impl Agents for RayCast {
    fn names(&self) -> ChoiceNames {
        ChoiceNames {
            policies: ["passive", "random", "exhaustive", "ideal"].map(String::from).to_vec(),
            backends: vec!["embedded".into()],
            chains: vec!["paper".into()],
            detectors: vec!["gt".into()],
        }
    }
    fn defaults(&self) -> Choice {
        Choice { policy: "ideal".into(), backend: "embedded".into(), chain: "paper".into(), detector: "gt".into(), motion: Motion::Drive }
    }
    fn specs(&self, choice: &Choice, _: Purpose) -> Result<Vec<PolicySpec>, String> {
        choice.policy.split(',').map(|p| p.trim().parse::<PolicySpec>().map_err(|e| e.to_string())).collect()
    }
    fn with_senses(&self, _: &Choice, purpose: Purpose, seed: u64, run: &mut dyn FnMut(Senses<'_>)) -> Result<(), String> {
        if purpose == Purpose::Episode {
            if let Some(gate) = self.gate.lock().unwrap().take() {
                gate.recv().ok();
            }
        }
        let c = Catalog::embedded();
        run(Senses {
            perception: Perception::ray_cast_default(c, Default::default()).seed(seed),
            context: BuildContext::new(c),
            renders: false,
        });
        Ok(())
    }
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("roep-web-server-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn start(name: &str, max_clients: usize) -> (SocketAddr, mpsc::Sender<()>, PathBuf) {
    let dir = scratch(name);
    let (open, gate) = mpsc::channel();
    let config = ServeConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        scenarios: PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../scenarios"),
        traces: dir.join("traces"),
        views: dir.join("views"),
        limits: Limits { max_clients, ..Limits::default() },
    };
    let server = Server::bind(config, Arc::new(RayCast { gate: Mutex::new(Some(gate)) })).unwrap();
    let addr = server.local_addr();
    std::thread::spawn(move || server.run().unwrap());
    (addr, open, dir)
}

/// One request; the status and the body as JSON (or as a string when it is not JSON).
fn http(addr: SocketAddr, method: &str, path: &str, body: &[u8]) -> (u16, Value) {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
    let head = format!(
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
        body.len()
    );
    s.write_all(head.as_bytes()).unwrap();
    s.write_all(body).ok();
    let mut out = Vec::new();
    s.read_to_end(&mut out).ok();
    let text = String::from_utf8_lossy(&out).into_owned();
    let status = text.split_whitespace().nth(1).and_then(|c| c.parse().ok()).unwrap_or(0);
    let body = text.split_once("\r\n\r\n").map(|(_, b)| b).unwrap_or("");
    (status, serde_json::from_str(body).unwrap_or(Value::String(body.to_string())))
}

fn post(addr: SocketAddr, path: &str, body: Value) -> (u16, Value) {
    http(addr, "POST", path, body.to_string().as_bytes())
}

/// An open event stream: each `data:` line as JSON.
struct Events(BufReader<TcpStream>);

impl Events {
    fn open(addr: SocketAddr) -> Result<Events, String> {
        let mut s = TcpStream::connect(addr).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
        write!(s, "GET /api/events HTTP/1.1\r\nHost: {addr}\r\n\r\n").unwrap();
        let mut r = BufReader::new(s);
        let mut status = String::new();
        r.read_line(&mut status).unwrap();
        if !status.contains(" 200 ") {
            return Err(status);
        }
        Ok(Events(r))
    }

    fn next(&mut self) -> Value {
        loop {
            let mut line = String::new();
            assert!(self.0.read_line(&mut line).unwrap() > 0, "the stream ended");
            if let Some(data) = line.strip_prefix("data: ") {
                return serde_json::from_str(data.trim_end()).unwrap();
            }
        }
    }

    /// Events up to and including the first of `kind`.
    fn until(&mut self, kind: &str) -> Vec<Value> {
        let mut seen = Vec::new();
        loop {
            let e = self.next();
            let done = e["type"] == json!(kind);
            seen.push(e);
            if done {
                return seen;
            }
        }
    }
}

fn ask(question: &str) -> Value {
    json!({
        "scene": { "scenario": "table_a1_2.toml" },
        "question": question,
        "choice": { "policy": "ideal", "backend": "embedded", "chain": "paper", "detector": "gt", "motion": "drive" },
    })
}

#[test]
fn a_question_streams_to_every_watcher_and_a_second_one_waits_its_turn() {
    let (addr, open_gate, dir) = start("ask", 3);
    let (status, options) = http(addr, "GET", "/api/options", b"");
    assert_eq!(status, 200);
    assert!(options["scenarios"].as_array().unwrap().contains(&json!("table_a1_2.toml")), "{options}");
    let mut a = Events::open(addr).unwrap();
    let mut b = Events::open(addr).unwrap();
    assert_eq!(a.next()["type"], json!("snapshot"));
    assert_eq!(b.next()["type"], json!("snapshot"));

    let (status, body) = post(addr, "/api/ask", ask("Is there an eraser on the table?"));
    assert_eq!(status, 202, "{body}");
    // The episode waits at the gate: a second question is refused with what the robot is doing.
    let (status, body) = post(addr, "/api/ask", ask("Is there a mug on the table?"));
    assert_eq!(status, 409, "{body}");
    assert!(body["error"].as_str().unwrap().contains("answering \"Is there an eraser on the table?\""), "{body}");
    open_gate.send(()).unwrap();

    let events = a.until("answer");
    let kinds: Vec<&str> = events.iter().map(|e| e["type"].as_str().unwrap()).collect();
    assert_eq!(kinds[0], "episode");
    assert!(kinds.iter().filter(|k| **k == "view").count() >= 2, "the robot looks again: {kinds:?}");
    assert!(kinds.contains(&"decision") && kinds.contains(&"move"), "{kinds:?}");
    let seqs: Vec<u64> = events.iter().map(|e| e["seq"].as_u64().unwrap()).collect();
    assert!(seqs.windows(2).all(|w| w[0] < w[1]), "numbered in order: {seqs:?}");
    let mv = events.iter().find(|e| e["type"] == json!("move")).unwrap();
    assert!(mv["topdown"].as_str().unwrap().contains("#1f77b4"), "the LiDAR scan is drawn in drive mode");
    let answer = &events.last().unwrap()["answer"];
    assert_eq!(
        (answer["answer"].clone(), answer["truth"].clone(), answer["correct"].clone()),
        (json!(true), json!(true), json!(true)),
        "{answer}"
    );
    assert_eq!(b.until("answer").last().unwrap()["answer"], *answer, "every watcher sees the same episode");
    // Views of ray-cast perception are not rendered: no image to fetch, and the page is told so.
    let view = events.iter().find(|e| e["type"] == json!("view")).unwrap();
    assert!(view["view"]["url"].is_null(), "{view}");

    // A tab that opens now gets the finished episode in its first message.
    let mut c = Events::open(addr).unwrap();
    let snap = c.next();
    assert_eq!(snap["episode"]["status"], json!("answered"), "{snap}");
    // One more than --max-clients is refused; a closed tab frees its place once the server
    // next writes to it.
    let refused = Events::open(addr).err().unwrap_or_default();
    assert!(refused.contains(" 503 "), "{refused}");
    drop(c);
    assert_eq!(post(addr, "/api/ask", ask("Is there a laptop on the table?")).0, 202);
    a.until("answer");
    let start = Instant::now();
    while Events::open(addr).is_err() {
        assert!(start.elapsed() < Duration::from_secs(10), "the closed tab's place was never freed");
        std::thread::sleep(Duration::from_millis(50));
    }
    // Every episode asked on the page is a trace the viewer can open.
    let asks = std::fs::read_to_string(dir.join("traces").join("serve-asks.jsonl")).unwrap();
    assert_eq!(asks.lines().count(), 2);
}

#[test]
fn bad_input_gets_a_message_and_the_server_lives_on() {
    let (addr, open_gate, _) = start("bad", 4);
    open_gate.send(()).unwrap();
    let cases: [(&str, &str, Vec<u8>, u16, &str); 7] = [
        ("GET", "/api/scene?scenario=nope.toml", vec![], 404, "unknown scenario `nope.toml`"),
        ("GET", "/api/scene?level=L9", vec![], 422, "unknown level"),
        ("POST", "/api/ask", ask("What colour is the mug?").to_string().into_bytes(), 422, "I can only answer"),
        ("POST", "/api/ask", ask("Is there a giraffe on the table?").to_string().into_bytes(), 422, "I do not know that object"),
        ("POST", "/api/ask", b"{not json".to_vec(), 400, "JSON"),
        ("POST", "/api/ask", vec![b' '; 70_000], 413, "over 64 KB"),
        ("GET", "/api/traces/..%2FCargo.toml", vec![], 404, "no traces file"),
    ];
    for (method, path, body, want, says) in cases {
        let (status, reply) = http(addr, method, path, &body);
        assert_eq!(status, want, "{method} {path}: {reply}");
        assert!(reply["error"].as_str().unwrap_or("").contains(says), "{method} {path}: {reply}");
    }
    let mut unknown = ask("Is there a mug on the table?");
    unknown["choice"]["policy"] = json!("oracle");
    let (status, reply) = post(addr, "/api/ask", unknown);
    assert_eq!(status, 400);
    assert!(reply["error"].as_str().unwrap().contains("unknown policy `oracle`"), "{reply}");
    // A page from elsewhere, through a DNS name rebound to 127.0.0.1, is refused.
    let mut s = TcpStream::connect(addr).unwrap();
    write!(s, "GET /api/options HTTP/1.1\r\nHost: rebound.example:80\r\nConnection: close\r\n\r\n").unwrap();
    let mut out = String::new();
    s.read_to_string(&mut out).unwrap();
    assert!(out.starts_with("HTTP/1.1 403"), "{out}");
    // A page of another origin cannot stop an evaluation, nor ask, even with a loopback Host.
    for path in ["/api/eval/stop", "/api/ask"] {
        let mut s = TcpStream::connect(addr).unwrap();
        let body = ask("Is there a mug on the table?").to_string();
        write!(
            s,
            "POST {path} HTTP/1.1\r\nHost: {addr}\r\nOrigin: http://evil.example\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
            body.len()
        )
        .unwrap();
        let mut out = String::new();
        s.read_to_string(&mut out).unwrap();
        assert!(out.starts_with("HTTP/1.1 403") && out.contains("other origins"), "{path}: {out}");
    }
    let (status, reply) = http(addr, "POST", "/api/eval/stop", b"stop=1");
    assert_eq!(status, 400, "a form's body is not JSON: {reply}");
    assert_eq!(http(addr, "GET", "/", b"").0, 200, "the page is still served");
}

#[test]
fn an_evaluation_from_the_page_reports_per_level_and_its_traces_open_in_the_viewer() {
    let (addr, _gate, _) = start("eval", 4);
    let req = json!({
        "choice": { "policy": "passive,ideal", "backend": "embedded", "chain": "paper", "detector": "gt", "motion": "teleport" },
        "level": "L1,L3", "episodes": 10, "seed": 3, "traces": true,
    });
    let (status, body) = post(addr, "/api/eval", req.clone());
    assert_eq!(status, 202, "{body}");
    let start = Instant::now();
    let state = loop {
        let (_, s) = http(addr, "GET", "/api/eval", b"");
        if s["status"] != json!("running") {
            break s;
        }
        assert!(start.elapsed() < Duration::from_secs(120), "{s}");
        std::thread::sleep(Duration::from_millis(100));
    };
    assert_eq!(state["status"], json!("done"), "{state}");
    assert_eq!((state["done"].clone(), state["total"].clone()), (json!(40), json!(40)));
    let tables = state["tables"].as_array().unwrap();
    assert_eq!(tables.iter().map(|t| t["policy"].as_str().unwrap()).collect::<Vec<_>>(), ["passive", "ideal"]);
    let ideal_l3 = &tables[1]["levels"][1];
    assert_eq!(ideal_l3["level"], json!("L3-2-occ"));
    assert!(
        ideal_l3["accuracy"].as_f64().unwrap() > tables[0]["levels"][1]["accuracy"].as_f64().unwrap(),
        "looking around beats passive on occluded scenes: {state}"
    );
    let too_many = json!({ "level": "all", "episodes": 1_000_000 });
    let (status, body) = post(addr, "/api/eval", too_many);
    assert_eq!(status, 400, "{body}");
    assert!(body["error"].as_str().unwrap().contains("--max-eval-episodes"), "{body}");

    let file = state["trace_file"].as_str().unwrap().to_string();
    let (status, listing) = http(addr, "GET", &format!("/api/traces/{file}"), b"");
    assert_eq!(status, 200, "{listing}");
    assert_eq!(listing["total"], json!(40));
    let (status, episode) = http(addr, "GET", &format!("/api/traces/{file}/0"), b"");
    assert_eq!(status, 200, "{episode}");
    assert!(!episode["steps"].as_array().unwrap().is_empty());
    assert!(episode["steps"][0]["view_note"].as_str().unwrap().contains("kept no images"), "{episode}");
}
