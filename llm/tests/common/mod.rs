//! Shared by the integration tests: the embedded model, and a real llama.cpp server on
//! loopback (started by the test, killed on drop).
#![allow(dead_code)]

use roep_llm::{EmbeddedBackend, EmbeddedConfig};
use std::io::{BufRead, BufReader};
use std::net::TcpListener;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// One model computing at a time in a test process. llama.cpp's workers spin while they wait,
/// so two models at once on two cores slow each other down many times over: the embedded tests
/// took 75 s run in parallel and 8 s one after another.
pub fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|p| p.into_inner())
}

pub fn embedded() -> EmbeddedBackend {
    EmbeddedBackend::load(&EmbeddedConfig::default()).unwrap_or_else(|e| panic!("embedded model unavailable: {e}"))
}

fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// A llama.cpp OpenAI-compatible server (the `xllamacpp` wheel from scripts/requirements.txt)
/// serving the embedded model's GGUF on 127.0.0.1.
pub struct LlamaServer {
    child: Child,
    pub base_url: String,
}

impl LlamaServer {
    /// Fails the test with the reason (never skips) when the server cannot be started.
    pub fn start() -> Self {
        Self::start_with_threads(2)
    }

    /// [`LlamaServer::start`] with `threads` compute threads.
    pub fn start_with_threads(threads: usize) -> Self {
        let python = std::env::var_os("ROEP_PYTHON").map(PathBuf::from).unwrap_or_else(|| repo_root().join(".venv/bin/python"));
        assert!(
            python.is_file(),
            "no Python at {}: run `bash scripts/setup.sh` (it installs xllamacpp, llama.cpp's server, into .venv)",
            python.display()
        );
        let model = roep_llm::locate_model().unwrap_or_else(|e| panic!("{e}"));
        // A free port: bind port 0, note it, release it for the server.
        let port = TcpListener::bind("127.0.0.1:0").and_then(|l| l.local_addr()).map(|a| a.port()).expect("no free loopback port");
        let script = repo_root().join("llm/tests/support/llama_server.py");
        let mut child = Command::new(&python)
            .arg(&script)
            .arg(&model)
            .arg(port.to_string())
            .arg(threads.to_string())
            .stdin(Stdio::piped()) // closing it (our exit) stops the server
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {} {}: {e}", python.display(), script.display()));
        let stdout = child.stdout.take().expect("piped stdout");
        let stderr = child.stderr.take().expect("piped stderr");
        let (tx, rx) = mpsc::channel::<String>();
        let tx2 = tx.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                let _ = tx.send(line);
            }
        });
        // The server logs to stderr; keep the last lines for a failure message.
        let log = std::sync::Arc::new(std::sync::Mutex::new(Vec::<String>::new()));
        let log2 = log.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                let mut l = log2.lock().unwrap_or_else(|p| p.into_inner());
                l.push(line);
                if l.len() > 40 {
                    l.remove(0);
                }
            }
            let _ = tx2.send("EXITED".into());
        });
        let deadline = Instant::now() + Duration::from_secs(90);
        let mut server = LlamaServer { child, base_url: format!("http://127.0.0.1:{port}") };
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match rx.recv_timeout(left) {
                Ok(line) if line.starts_with("READY") => break,
                Ok(line) if line == "EXITED" => {
                    let l = log.lock().unwrap_or_else(|p| p.into_inner()).join("\n");
                    panic!("llama.cpp server exited before it was ready (is xllamacpp installed? run `bash scripts/setup.sh`):\n{l}");
                }
                Ok(_) => {}
                Err(_) => panic!("llama.cpp server not ready after 90 s"),
            }
        }
        server.wait_healthy(deadline);
        server
    }

    fn wait_healthy(&mut self, deadline: Instant) {
        let addr = self.base_url.trim_start_matches("http://").to_string();
        loop {
            if let Ok(mut s) = std::net::TcpStream::connect(&addr) {
                use std::io::{Read, Write};
                let _ = s.set_read_timeout(Some(Duration::from_secs(2)));
                let _ = write!(s, "GET /health HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n");
                let mut resp = String::new();
                let _ = s.read_to_string(&mut resp);
                if resp.starts_with("HTTP/1.1 200") {
                    return;
                }
            }
            assert!(Instant::now() < deadline, "llama.cpp server at {} never became healthy", self.base_url);
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

impl Drop for LlamaServer {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
