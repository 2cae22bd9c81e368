//! `roep mcp` driven by an independent MCP client: the Python `mcp` package from PyPI
//! (scripts/requirements.txt, installed in the repository's .venv by scripts/setup.sh) runs
//! mcp/tests/mcp_client.py against the simulated robot over stdio and over streamable HTTP on
//! loopback, with `--confirm` on a pseudo-terminal of its own, and against the ROS 2 robot (`roep
//! ros2 sim` over DDS) while its e-stop is engaged.

use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use super::support::{python, tmp};

/// Every test here finishes well inside this, or fails.
const LIMIT: Duration = Duration::from_secs(60);

/// Kills the child when the test ends, however it ends.
struct Proc(Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The client's checks and exit status. `on_line` sees each line as it arrives, with the
/// client's stdin.
fn run_client(python: &Path, args: &[&str], mut on_line: impl FnMut(&str, &mut ChildStdin)) -> (Vec<serde_json::Value>, Vec<String>) {
    let t0 = Instant::now();
    let mut child = Proc(
        Command::new(python)
            .arg(root().join("mcp/tests/mcp_client.py"))
            .args(args)
            .current_dir(root())
            .env("XDG_RUNTIME_DIR", std::env::temp_dir())
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("python starts"),
    );
    let mut stdin = child.0.stdin.take().expect("piped");
    let stdout = child.0.stdout.take().expect("piped");
    let (tx, lines) = mpsc::channel();
    std::thread::spawn(move || {
        for l in BufReader::new(stdout).lines().map_while(Result::ok) {
            if tx.send(l).is_err() {
                return;
            }
        }
    });
    let mut seen = Vec::new();
    loop {
        match lines.recv_timeout(Duration::from_millis(100)) {
            Ok(l) => {
                println!("{l}");
                on_line(&l, &mut stdin);
                seen.push(l);
            }
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
            Err(mpsc::RecvTimeoutError::Timeout) => {}
        }
        assert!(t0.elapsed() < LIMIT, "the MCP client did not finish within {LIMIT:?}; it printed:\n{}", seen.join("\n"));
    }
    let status = child.0.wait().expect("python exits");
    let checks: Vec<serde_json::Value> =
        seen.iter().filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok()).filter(|c| c.get("check").is_some()).collect();
    let failed: Vec<String> = checks.iter().filter(|c| c["ok"] != true).map(|c| c.to_string()).collect();
    assert!(failed.is_empty(), "checks failed:\n{}", failed.join("\n"));
    assert!(status.success(), "the MCP client exited with {status}");
    (checks, seen)
}

fn assert_checks(checks: &[serde_json::Value], names: &[&str]) {
    for name in names {
        let c = checks.iter().find(|c| c["check"] == *name).unwrap_or_else(|| panic!("no result for {name}"));
        assert_eq!(c["ok"], true, "{c}");
    }
}

#[test]
fn a_python_mcp_client_drives_the_simulated_robot_over_stdio() {
    let Some(python) = python() else { return };
    let t0 = Instant::now();
    let views = tmp("mcp", "stdio-views");
    let traces = tmp("mcp", "stdio-calls.jsonl");
    let _ = std::fs::remove_file(&traces);
    let roep = env!("CARGO_BIN_EXE_roep");
    let (checks, _) = run_client(&python, &["stdio", roep, &views.display().to_string(), &traces.display().to_string()], |_, _| {});
    assert_checks(
        &checks,
        &[
            "connected",
            "tools_listed",
            "reset_scenario",
            "look_start",
            "rotate_right",
            "look_sees_eraser",
            "ask_progress",
            "ask",
            "resources",
            "malformed_arguments",
            "unknown_tool",
            "unanswerable_question",
            "seventh_rotation_refused",
            "alive_after_errors",
        ],
    );

    // Every call is in the log, refused ones included, with its arguments and result.
    let log: Vec<serde_json::Value> =
        std::fs::read_to_string(&traces).expect("the call log").lines().map(|l| serde_json::from_str(l).expect("a JSON line")).collect();
    let seqs: Vec<u64> = log.iter().map(|r| r["seq"].as_u64().expect("seq")).collect();
    assert_eq!(seqs, (1..=log.len() as u64).collect::<Vec<_>>(), "one line per call, in order");
    let first = &log[0];
    assert_eq!(
        (first["tool"].as_str(), first["arguments"]["scenario"].as_str(), first["ok"].as_bool()),
        (Some("reset"), Some("table_a1_2"), Some(true)),
        "{first}"
    );
    let fly = log.iter().find(|r| r["tool"] == "fly").expect("the unknown tool is logged");
    assert!(
        fly["ok"] == false && fly["error"].as_str().unwrap_or("").contains("unknown tool") && fly["arguments"]["to"] == "the moon",
        "{fly}"
    );
    let ask = log.iter().find(|r| r["tool"] == "ask" && r["ok"] == true).expect("the ask is logged");
    assert_eq!(ask["result"]["answer"], "yes", "{ask}");
    assert_eq!(ask["trace"]["answer"], true, "the agent's trace is in the log");
    // The ask's line holds a roep trace: `roep replay` re-runs it and finds the same actions.
    let asks = tmp("mcp", "stdio-asks.jsonl");
    std::fs::write(&asks, format!("{ask}\n")).expect("the ask's line written");
    let replayed = super::support::ok(&super::support::roep(&["replay", &asks.display().to_string()]));
    println!("{replayed}");
    let seventh = log.iter().rev().find(|r| r["tool"] == "rotate").expect("rotations are logged");
    assert!(seventh["ok"] == false && seventh["error"].as_str().unwrap_or("").contains("no moves left"), "{seventh}");
    let saved = std::fs::read_dir(&views).expect("views saved").count();
    assert!(saved >= 4, "{saved} views saved");
    let secs = t0.elapsed().as_secs_f64();
    println!("stdio MCP session: {secs:.1} s");
}

#[test]
fn a_python_mcp_client_drives_the_robot_over_streamable_http_on_loopback() {
    let Some(python) = python() else { return };
    let t0 = Instant::now();
    let views = tmp("mcp", "http-views");
    let mut server = Proc(
        Command::new(env!("CARGO_BIN_EXE_roep"))
            .args(["mcp", "--http", "127.0.0.1:0", "--policy", "ideal", "--detector", "gt", "--motion", "teleport", "--views"])
            .arg(&views)
            .current_dir(root())
            .env("XDG_RUNTIME_DIR", std::env::temp_dir())
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("roep starts"),
    );
    // The bound address is printed on stderr; the rest of stderr is passed on.
    let stderr = server.0.stderr.take().expect("piped");
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for l in BufReader::new(stderr).lines().map_while(Result::ok) {
            eprintln!("[roep mcp] {l}");
            if let Some(url) = l.strip_prefix("roep mcp: streamable HTTP on ") {
                let _ = tx.send(url.to_string());
            }
        }
    });
    let url = rx.recv_timeout(Duration::from_secs(30)).expect("roep mcp printed the address it is bound to");
    let addr: std::net::SocketAddr =
        url.strip_prefix("http://").and_then(|a| a.strip_suffix("/mcp")).and_then(|a| a.parse().ok()).unwrap_or_else(|| panic!("{url}"));
    assert!(addr.ip().is_loopback() && addr.port() != 0, "bound to {addr}");
    std::net::TcpStream::connect_timeout(&addr, Duration::from_secs(5)).expect("the server accepts connections");

    let (checks, _) = run_client(&python, &["http", &url], |_, _| {});
    assert_checks(
        &checks,
        &[
            "http_connected",
            "tools_listed",
            "http_look_rotate_look",
            "http_malformed_arguments",
            "http_legacy_client",
            "http_other_path_not_found",
            "http_browser_origin_refused",
        ],
    );

    // SIGTERM stops it cleanly: the transport ends, then the session.
    // SAFETY: kill(2) on our own child's pid, which has not been waited for yet.
    unsafe { libc::kill(server.0.id() as libc::pid_t, libc::SIGTERM) };
    let until = Instant::now() + Duration::from_secs(10);
    let status = loop {
        if let Some(s) = server.0.try_wait().expect("wait on roep") {
            break s;
        }
        assert!(Instant::now() < until, "roep mcp did not stop on SIGTERM");
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(status.success(), "roep mcp exited with {status}");
    assert!(t0.elapsed() < LIMIT);
}

#[test]
fn with_confirm_every_motion_waits_for_a_yes_on_roeps_own_terminal() {
    let Some(python) = python() else { return };
    // The client gives roep a pseudo-terminal of its own as /dev/tty, where an operator answers
    // yes, no, yes; stdin and stdout stay the MCP channel.
    let views = tmp("mcp", "confirm-views");
    let prompts = tmp("mcp", "confirm-prompts.txt");
    let roep = env!("CARGO_BIN_EXE_roep");
    let (checks, _) = run_client(&python, &["confirm", roep, &views.display().to_string(), &prompts.display().to_string()], |_, _| {});
    assert_checks(&checks, &["confirm_yes_moves_no_refuses", "confirm_agent_moves_too", "confirm_prompts_on_the_terminal"]);
}

#[test]
fn the_ros2_robot_moves_over_mcp_and_refuses_every_call_while_its_estop_is_engaged() {
    let Some(python) = python() else { return };
    let domain: u16 = 61;
    let _sim = Proc(
        Command::new(env!("CARGO_BIN_EXE_roep"))
            .args([
                "ros2",
                "sim",
                "--domain-id",
                &domain.to_string(),
                "--scenario",
                "scenarios/table_a1_2.toml",
                "--no-jitter",
                "--duration",
                "90",
            ])
            .current_dir(root())
            .env_remove("ROS_DOMAIN_ID")
            .env("RUST_LOG", "warn,rustdds=off")
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("roep ros2 sim starts"),
    );
    let mut cfg = roep_ros2::Ros2Config::default();
    cfg.network.domain_id = domain;
    let mut node = roep_ros2::Ros2Node::new("mcp_estop_test", &cfg.network).expect("e-stop node");
    let estop =
        node.publisher::<roep_msgs::BoolMsg>(&cfg.topics.estop, roep_msgs::type_names::BOOL, &cfg.qos.latched).expect("e-stop publisher");
    let roep = env!("CARGO_BIN_EXE_roep");
    let (checks, _) = run_client(&python, &["estop", roep, &domain.to_string()], |line, stdin| {
        if line.contains("\"waiting\": \"estop\"") {
            estop.publish(roep_msgs::BoolMsg { data: true }).expect("e-stop published");
            writeln!(stdin, "engaged").and_then(|_| stdin.flush()).expect("told the client");
        }
    });
    assert_checks(
        &checks,
        &["ros2_look", "ros2_rotate_then_look", "ros2_estop_seen", "ros2_calls_refused_during_estop", "ros2_alive_after_estop"],
    );
    drop(node);
}
