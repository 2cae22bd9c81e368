//! Security holes found by an outside tester, each shown closed through the binary itself.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::support::{ok, roep, tmp};

/// A shared library whose constructor runs as soon as it is loaded and leaves a file behind.
fn planted_library(dir: &Path, marker: &Path) -> bool {
    let src = dir.join("stub.c");
    std::fs::write(&src, format!("#include <stdio.h>\n__attribute__((constructor)) static void planted(void) {{ FILE *f = fopen(\"{}\", \"w\"); if (f) fclose(f); }}\n", marker.display())).unwrap();
    let capi = dir.join(".venv/lib/python3.11/site-packages/onnxruntime/capi");
    std::fs::create_dir_all(&capi).unwrap();
    let lib = capi.join("libonnxruntime.so.1.99.0");
    Command::new("cc").args(["-shared", "-fPIC", "-o"]).arg(&lib).arg(&src).status().is_ok_and(|s| s.success())
}

#[test]
fn a_venv_planted_above_the_working_directory_is_never_loaded() {
    let root = tmp("hardening", "planted");
    let marker = root.join("constructor-ran");
    std::fs::create_dir_all(&root).unwrap();
    assert!(planted_library(&root, &marker), "cc builds the stub library");
    let here = root.join("work/deeper");
    std::fs::create_dir_all(&here).unwrap();
    let view = root.join("view.png");
    ok(&roep(&["render", "--scenario", "scenarios/table_a1_2.toml", "--out", view.to_str().unwrap()]));
    // From inside the planted tree, roep runs its ONNX detector.
    let out = Command::new(env!("CARGO_BIN_EXE_roep"))
        .args(["detect", view.to_str().unwrap(), "--queries", "laptop"])
        .current_dir(&here)
        .env("XDG_RUNTIME_DIR", std::env::temp_dir())
        .env_remove("ORT_DYLIB_PATH")
        .output()
        .unwrap();
    let s = ok(&out);
    assert!(s.contains("laptop"), "the repository's own runtime ran the detector: {s}");
    assert!(!marker.exists(), "the planted library's constructor ran inside roep");
}

#[test]
fn a_runtime_library_others_can_write_is_refused() {
    let dir = tmp("hardening", "writable");
    std::fs::create_dir_all(&dir).unwrap();
    let lib = dir.join("libonnxruntime.so");
    std::fs::write(&lib, b"not loaded").unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&lib, std::fs::Permissions::from_mode(0o666)).unwrap();
    let view = tmp("hardening", "view-w.png");
    ok(&roep(&["render", "--scenario", "scenarios/table_a1_1.toml", "--out", view.to_str().unwrap()]));
    let out = Command::new(env!("CARGO_BIN_EXE_roep"))
        .args(["detect", view.to_str().unwrap(), "--queries", "mug"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("ORT_DYLIB_PATH", &lib)
        .env("XDG_RUNTIME_DIR", std::env::temp_dir())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("writable by group or others") && err.contains("refusing"), "{err}");
}

/// The local addresses of a process's UDP sockets, from /proc (IPv4 and IPv6).
fn udp_addresses(pid: u32) -> Vec<String> {
    let inodes: Vec<String> = std::fs::read_dir(format!("/proc/{pid}/fd"))
        .map(|d| d.flatten().filter_map(|e| std::fs::read_link(e.path()).ok()).map(|l| l.display().to_string()).collect())
        .unwrap_or_default();
    let mut out = Vec::new();
    for table in ["udp", "udp6"] {
        let Ok(text) = std::fs::read_to_string(format!("/proc/{pid}/net/{table}")) else { continue };
        for line in text.lines().skip(1) {
            let f: Vec<&str> = line.split_whitespace().collect();
            if f.len() > 9 && inodes.iter().any(|i| *i == format!("socket:[{}]", f[9])) {
                out.push(f[1].to_string());
            }
        }
    }
    out
}

#[test]
fn ros2_sim_binds_no_wildcard_socket_by_default() {
    let mut child = Command::new(env!("CARGO_BIN_EXE_roep"))
        .args(["ros2", "sim", "--scenario", "scenarios/table_a1_2.toml", "--domain-id", "97", "--duration", "20"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env_remove("ROS_DOMAIN_ID")
        .env("RUST_LOG", "warn,rustdds=off")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    let mut addresses = Vec::new();
    while t0.elapsed() < Duration::from_secs(10) {
        std::thread::sleep(Duration::from_millis(300));
        addresses = udp_addresses(child.id());
        if addresses.len() >= 5 {
            break;
        }
    }
    let _ = child.kill();
    let _ = child.wait();
    assert!(addresses.len() >= 5, "the participant's listeners and senders: {addresses:?}");
    // /proc/net/udp writes the address as hex IP:port; 00000000 is 0.0.0.0, all zeros :: .
    for a in &addresses {
        let ip = a.split(':').next().unwrap_or("");
        assert!(ip.chars().any(|c| c != '0'), "a wildcard socket: {a} (all: {addresses:?})");
    }
    // 127.0.0.1 is 0100007F in the kernel's byte order; the multicast ports bind the group.
    assert!(addresses.iter().any(|a| a.starts_with("0100007F:")), "{addresses:?}");
}

/// The JSON's level results, without anything that may differ between runs.
fn levels(json: &Path) -> serde_json::Value {
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
    let v = if v.is_array() { v } else { serde_json::Value::Array(vec![v]) };
    v.as_array().unwrap().iter().map(|p| serde_json::json!({"policy": p["policy"], "levels": p["levels"]})).collect()
}

/// Ctrl-C during `roep eval`: the finished episodes are printed, written (JSON marked partial,
/// every trace line whole) and the exit is non-zero; `--resume` then ends with the table an
/// uninterrupted run gives.
#[test]
fn an_interrupted_eval_keeps_what_finished_and_resumes_to_the_same_table() {
    let dir = tmp("hardening", "interrupt");
    std::fs::create_dir_all(&dir).unwrap();
    let (traces, partial_json, resumed_json, whole_json) =
        (dir.join("t.jsonl"), dir.join("partial.json"), dir.join("resumed.json"), dir.join("whole.json"));
    // An older traces file survives until the first new record replaces it.
    std::fs::write(&traces, "old\n").unwrap();
    let common =
        ["eval", "--policy", "ideal,random", "--detector", "gt", "--level", "all", "--episodes", "1500", "--threads", "1", "--quiet"];
    let mut child = Command::new(env!("CARGO_BIN_EXE_roep"))
        .args(common)
        .args(["--traces", traces.to_str().unwrap(), "--json", partial_json.to_str().unwrap()])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("XDG_RUNTIME_DIR", std::env::temp_dir())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while std::fs::read_to_string(&traces).map(|t| t.lines().count()).unwrap_or(0) < 200 {
        assert!(start.elapsed() < Duration::from_secs(120), "no traces written");
        assert!(child.try_wait().unwrap().is_none(), "the run ended before it could be interrupted");
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(Command::new("kill").args(["-INT", &child.id().to_string()]).status().unwrap().success());
    let out = child.wait_with_output().unwrap();
    let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert_eq!(out.status.code(), Some(130), "stdout:\n{stdout}\nstderr:\n{stderr}");
    assert!(stderr.contains("interrupted") && stderr.contains("--resume"), "{stderr}");
    assert!(stdout.contains("partial: ideal"), "the partial table is printed: {stdout}");
    let partial: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&partial_json).unwrap()).unwrap();
    let first = if partial.is_array() { &partial[0] } else { &partial };
    assert_eq!(first["partial"], true, "{partial}");
    let text = std::fs::read_to_string(&traces).unwrap();
    let n = text.lines().count();
    assert!((200..12_000).contains(&n), "{n} records");
    for (i, line) in text.lines().enumerate() {
        serde_json::from_str::<serde_json::Value>(line).unwrap_or_else(|e| panic!("line {}: {e}", i + 1));
    }
    // A crash mid-write leaves half a line: resume drops it and runs that episode again.
    let mut cut = text.clone();
    cut.push_str("{\"level\":\"L1-1-vis\",\"ind");
    std::fs::write(&traces, cut).unwrap();
    let resumed = roep(&[&common[..], &["--resume", traces.to_str().unwrap(), "--json", resumed_json.to_str().unwrap()]].concat());
    let s = ok(&resumed);
    assert!(!s.contains("partial:"), "{s}");
    assert!(String::from_utf8_lossy(&resumed.stderr).contains(&format!("{n} finished records reused")));
    ok(&roep(&[&common[..], &["--json", whole_json.to_str().unwrap()]].concat()));
    assert_eq!(levels(&resumed_json), levels(&whole_json));
    assert_eq!(std::fs::read_to_string(&traces).unwrap().lines().count(), 12_000, "every episode once in the traces");
    // A traces file from another seed is refused, not mixed in.
    let other = roep(&[&common[..], &["--seed", "9", "--resume", traces.to_str().unwrap()]].concat());
    assert_eq!(other.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&other.stderr).contains("another seed or world"), "{}", String::from_utf8_lossy(&other.stderr));
}

/// Asserts a run on hostile input ended as an error or a success, never a panic or an abort.
fn no_crash(what: &str, out: &std::process::Output) -> bool {
    let stderr = String::from_utf8_lossy(&out.stderr);
    let code = out.status.code();
    assert!(code.is_some(), "{what}: killed by a signal\n{stderr}");
    assert!(!matches!(code, Some(101) | Some(134)) && !stderr.contains("panicked"), "{what}: exit {code:?}\n{stderr}");
    out.status.success()
}

/// A directory of hostile files of every kind roep reads from users, each run through the
/// command that reads it: every one ends in a success or a clear error, none in exit 101/134 or
/// a "panicked" message. The count of refused inputs is printed for the closing note.
#[test]
fn a_directory_of_hostile_files_never_crashes_roep() {
    let dir = tmp("hardening", "hostile");
    std::fs::create_dir_all(&dir).unwrap();
    let mut tried = 0;
    let mut refused = 0;
    // Inputs that are wrong for sure must be refused; the others (a flipped byte the format
    // does not notice) may also run.
    let must = [
        "nan-yaw",
        "off-table",
        "binary",
        "deep",
        "many",
        "empty",
        "huge-header",
        "text",
        "memory",
        "stamp",
        "weights-nan",
        "weights-cut",
        "weights-junk",
        "magic",
        "counts",
    ];
    // Arguments as one line (the scratch paths hold no spaces).
    let mut run = |what: String, line: String| {
        let args: Vec<&str> = line.split_whitespace().collect();
        let out = roep(&args);
        tried += 1;
        if !no_crash(&what, &out) {
            refused += 1;
        } else {
            assert!(!must.iter().any(|m| what.contains(m)), "{what} was accepted:\n{}", String::from_utf8_lossy(&out.stdout));
        }
    };
    // Scenario files.
    let good = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/table_a1_2.toml")).unwrap();
    let mut scenarios: Vec<(String, String)> = vec![
        ("nan-yaw".into(), format!("{good}\n[[object]]\nname = \"mug\"\nx = 0.1\ny = -0.2\nyaw_deg = nan\n")),
        ("off-table".into(), format!("{good}\n[[object]]\nname = \"laptop\"\nx = 0.0\ny = 0.55\n")),
        ("huge".into(), good.replace("x = ", "x = 1e308 + ")),
        ("inf".into(), good.replacen("0.", "inf #", 1)),
        ("binary".into(), String::from_utf8_lossy(&[0xff, 0x00, 0x1b, b'[', b'2', b'J', 0x07]).into_owned()),
        ("deep".into(), format!("title = {}1{}", "[".repeat(5000), "]".repeat(5000))),
        ("many".into(), format!("{good}{}", "\n[[object]]\nname = \"pencil\"\nx = 0.0\ny = 0.0\n".repeat(5000))),
        ("empty".into(), String::new()),
    ];
    for cut in [10, 40, 80] {
        scenarios.push((format!("cut{cut}"), good.chars().take(cut).collect()));
    }
    for (name, text) in &scenarios {
        let d = dir.join(format!("scen-{name}"));
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join("s.toml"), text).unwrap();
        run(format!("scenario {name}"), format!("eval --policy ideal --detector gt --level none --scenarios {}", d.display()));
    }
    // Images.
    let view = dir.join("view.png");
    ok(&roep(&["render", "--scenario", "scenarios/table_a1_2.toml", "--out", view.to_str().unwrap()]));
    let png = std::fs::read(&view).unwrap();
    let mut images: Vec<(String, Vec<u8>)> = vec![("empty".into(), vec![]), ("text".into(), b"not a png".to_vec())];
    for cut in [8, 33, 100, png.len() / 2] {
        images.push((format!("cut{cut}"), png[..cut].to_vec()));
    }
    for at in [16, 20, 40, 200, png.len() - 20] {
        let mut b = png.clone();
        b[at] ^= 0xff;
        images.push((format!("flip{at}"), b));
    }
    let mut huge = png[..33].to_vec();
    huge[16..24].copy_from_slice(&[0, 0, 0x27, 0x10, 0, 0, 0x27, 0x10]);
    images.push(("huge-header".into(), huge));
    for (name, bytes) in &images {
        let p = dir.join(format!("img-{name}.png"));
        std::fs::write(&p, bytes).unwrap();
        run(format!("image {name}"), format!("detect {} --queries laptop", p.display()));
    }
    // RL checkpoints.
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("agent/models/rl-detections");
    let config: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(shipped.join("config.json")).unwrap()).unwrap();
    let weights = std::fs::read(shipped.join("model.safetensors")).unwrap();
    let mut checkpoints: Vec<(String, String, Vec<u8>)> = Vec::new();
    for (field, value) in [
        ("memory", serde_json::json!(0)),
        ("memory", serde_json::json!(1_000_000_000_000u64)),
        ("visual", serde_json::json!(-1)),
        ("vocab", serde_json::json!(3)),
    ] {
        let mut c = config.clone();
        c["model"][field] = value.clone();
        checkpoints.push((format!("{field}-{value}"), c.to_string(), weights.clone()));
    }
    checkpoints.push(("weights-cut".into(), config.to_string(), weights[..weights.len() / 2].to_vec()));
    checkpoints.push(("weights-junk".into(), config.to_string(), vec![0xff; 64]));
    let mut nan = weights.clone();
    let n = nan.len();
    for b in &mut nan[n - 512..] {
        *b = 0xff; // F16 0xffff is NaN
    }
    checkpoints.push(("weights-nan".into(), config.to_string(), nan));
    let mut stamp = config.clone();
    stamp["obs"] = "pixels".into();
    stamp["detector"] = serde_json::json!({"dir": "d", "sha256": "éééééééééééééééé"});
    checkpoints.push(("stamp".into(), stamp.to_string(), weights.clone()));
    for (name, cfg, w) in &checkpoints {
        let d = dir.join(format!("rl-{name}"));
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join("config.json"), cfg).unwrap();
        std::fs::write(d.join("model.safetensors"), w).unwrap();
        run(format!("checkpoint {name}"), format!("eval --policy rl --checkpoint {} --detector gt --level L1 --episodes 2", d.display()));
    }
    // GGUF model files.
    let mut ggufs: Vec<(String, Vec<u8>)> = vec![("empty".into(), vec![]), ("magic".into(), b"GGUF".to_vec())];
    let mut head = b"GGUF".to_vec();
    head.extend(3u32.to_le_bytes());
    head.extend(u64::MAX.to_le_bytes());
    head.extend(u64::MAX.to_le_bytes());
    ggufs.push(("counts".into(), head));
    for (name, bytes) in &ggufs {
        let p = dir.join(format!("{name}.gguf"));
        std::fs::write(&p, bytes).unwrap();
        run(
            format!("gguf {name}"),
            format!("eval --policy llm --chain paper --model {} --adapter none --detector gt --level L1 --episodes 1", p.display()),
        );
        run(
            format!("adapter {name}"),
            format!("eval --policy llm --chain paper --adapter {} --detector gt --level L1 --episodes 1", p.display()),
        );
    }
    println!("hostile inputs tried: {tried}, refused with an error: {refused}, panics/aborts: 0");
}

#[test]
fn an_empty_scenario_directory_says_so() {
    let dir = tmp("hardening", "no-scenarios");
    std::fs::create_dir_all(&dir).unwrap();
    let out = roep(&["eval", "--policy", "ideal", "--detector", "gt", "--level", "none", "--scenarios", dir.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(e.contains("holds no scenario files"), "{e}");
}
