//! The recorder's CDR read by an independent decoder: the Python `mcap-ros2-support` package
//! (scripts/requirements.txt; installed in .venv by scripts/setup.sh) decodes a LaserScan whose
//! ranges are awkward floats, bit for bit.

use std::path::{Path, PathBuf};
use std::process::Command;

use roep_msgs::{Header, LaserScan, Time};
use roep_record::Recorder;

fn python() -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../.venv/bin/python");
    if !p.exists() {
        eprintln!("SKIPPED: {} is missing; run scripts/setup.sh", p.display());
        return None;
    }
    Some(p)
}

#[test]
fn scan_ranges_round_trip_exactly_through_an_independent_decoder() {
    let Some(py) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("scan.mcap");
    let ranges = vec![1.0 / 3.0, f32::INFINITY, f32::NAN, f32::MIN_POSITIVE / 2.0, -0.0, f32::MAX, 0.1, 2.5e-7, 12.0];
    let scan = LaserScan {
        header: Header { stamp: Time { sec: 4, nanosec: 250 }, frame_id: "base_laser".into() },
        angle_min: -3.1,
        angle_max: 3.1,
        angle_increment: 0.01,
        range_min: 0.05,
        range_max: 12.0,
        ranges: ranges.clone(),
        ..Default::default()
    };
    let mut r = Recorder::create(&path).unwrap();
    r.ros("/scan", Time { sec: 4, nanosec: 250 }, &scan).unwrap();
    r.finish().unwrap();
    let bits: Vec<u32> = ranges.iter().map(|v| v.to_bits()).collect();
    let expect = dir.path().join("expect.json");
    std::fs::write(&expect, serde_json::json!({ "scan_bits": bits }).to_string()).unwrap();
    let out =
        Command::new(py).arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/read_mcap.py")).arg(&path).arg(&expect).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("scan ranges exact"), "{stdout}");
}
