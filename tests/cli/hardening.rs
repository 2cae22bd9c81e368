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
