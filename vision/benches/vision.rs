//! Latency of the vision steps, as medians: `cargo bench -p roep-vision --bench vision`.
//!
//! The ONNX rows use the random-weight fixture model (tests/fixtures/owl_tiny.onnx): they time
//! this crate's pre/post-processing and ONNX Runtime's handling of a 768x768 input, not a
//! real OWL-ViT, whose transformer dominates its latency.

use std::path::Path;
use std::time::{Duration, Instant};

use roep_vision::description::{describe, PhraseTable};
use roep_vision::owl::{preprocess, OwlConfig, OwlDetector};
use roep_vision::runtime::RuntimeOptions;
use roep_vision::{BBox, Detection, Query, RgbImage};

fn median(mut f: impl FnMut(), warmup: usize, reps: usize) -> Duration {
    for _ in 0..warmup {
        f();
    }
    let mut times: Vec<Duration> = (0..reps)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed()
        })
        .collect();
    times.sort();
    times[reps / 2]
}

fn main() {
    let threads = std::env::var("ROEP_BENCH_THREADS").ok().and_then(|t| t.parse().ok()).unwrap_or(2);
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/owl_tiny.onnx");
    let mut config = OwlConfig::new(model);
    config.runtime = RuntimeOptions { threads };
    let mut det = match OwlDetector::new(config) {
        Ok(d) => d,
        Err(e) => {
            eprintln!("cannot load the fixture model: {e}");
            std::process::exit(1);
        }
    };
    let image = RgbImage::from_fn(256, 256, |x, y| [x as u8, y as u8, (x ^ y) as u8]).expect("256x256 image");
    let queries: Vec<Query> = ["mug", "laptop", "bank_card"].iter().map(|q| Query::new(*q)).collect();

    let mut rows: Vec<(String, Duration, usize)> = Vec::new();
    let reps = 30;
    rows.push((
        "preprocess 256x256 -> 768x768".into(),
        median(|| drop(std::hint::black_box(preprocess::pixel_values(&image, 768))), 3, reps),
        reps,
    ));
    rows.push((
        format!("OWL detect 256x256, 3 queries, {threads} threads (fixture)"),
        median(|| drop(std::hint::black_box(det.detect_image(&image, &queries).expect("detect"))), 3, reps),
        reps,
    ));

    // The same weights as two graphs: after the first view only the image graph runs.
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    let mut split = OwlConfig::split(fixtures.join("owl_tiny_text.onnx"), fixtures.join("owl_tiny_image.onnx"));
    split.runtime = RuntimeOptions { threads };
    let mut split = OwlDetector::new(split).expect("the split fixture loads");
    rows.push((
        format!("OWL detect, split graphs, text embeddings cached, {threads} threads (fixture)"),
        median(|| drop(std::hint::black_box(split.detect_image(&image, &queries).expect("detect"))), 3, reps),
        reps,
    ));
    assert_eq!(split.text_encodings(), Some((3, 1)), "three queries encoded once");

    // roep's trained detector (the shipped model) on a rendered-looking image.
    let catalog = roep_sim::Catalog::embedded();
    for t in [threads, 1] {
        let mut trained = match roep_vision::TrainedDetector::shipped(catalog, RuntimeOptions { threads: t }) {
            Ok(d) => d,
            Err(e) => {
                eprintln!("cannot load the shipped detector: {e}");
                std::process::exit(1);
            }
        };
        rows.push((
            format!("roep detector 256x256, all classes, {t} thread(s) (target <= 20 ms at 2)"),
            median(|| drop(std::hint::black_box(trained.detect_all(&image).expect("detect"))), 5, reps),
            reps,
        ));
        if t == 1 {
            break;
        }
    }
    match roep_vision::text::TextEmbedder::locate().and_then(|d| roep_vision::text::TextEmbedder::new(&d, RuntimeOptions { threads: 1 })) {
        Ok(mut m) => rows.push((
            "MiniLM embedding of one query, 1 thread".into(),
            median(|| drop(std::hint::black_box(m.embed(&["laptop computer"]).expect("embed"))), 3, reps),
            reps,
        )),
        Err(e) => eprintln!("MiniLM row skipped: {e}"),
    }

    let table = PhraseTable::default().with("mug", "a mug", "mugs", &["cup"]).with("laptop", "a laptop", "laptops", &[]).with(
        "bank_card",
        "a bank card",
        "bank cards",
        &[],
    );
    let labels = ["mug", "cup", "laptop", "bank_card", "pencil", "mug", "die", "die", "apple", "eraser"];
    let dets: Vec<Detection> = labels
        .iter()
        .enumerate()
        .map(|(i, l)| Detection {
            label: l.to_string(),
            score: 0.5,
            bbox: Some(BBox::from_corners(i as f32 * 20.0, 0.0, i as f32 * 20.0 + 15.0, 15.0)),
        })
        .collect();
    let reps_d = 1000;
    rows.push((
        "scene description, 10 detections".into(),
        median(|| drop(std::hint::black_box(describe(&dets, &table))), 50, reps_d),
        reps_d,
    ));

    let base = rows[0].1.as_secs_f64();
    println!("{:<72} {:>12} {:>6} {:>9}", "step", "median", "reps", "x prep");
    for (name, d, n) in rows {
        let s = d.as_secs_f64();
        let shown = if s >= 1e-3 { format!("{:.2} ms", s * 1e3) } else { format!("{:.2} us", s * 1e6) };
        println!("{name:<72} {shown:>12} {n:>6} {:>9.2}", s / base);
    }
}
