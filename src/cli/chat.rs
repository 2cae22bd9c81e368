//! `roep chat`: ask questions about a scene in plain language and watch the robot look.

use std::io::{BufRead, Read, Write};

use anyhow::Context;
use roep_agent::policy::Question;
use roep_sim::Level;

use super::narrate::{preview, SessionArgs};
use super::scene_pick::{generated, ScenePick};

/// Chat with the robot: ask whether something is on the table; it reasons, looks around and
/// answers. Each view is saved as a PNG and previewed in the terminal.
///
/// Commands:
///   /new [SEED]   a new generated scene (level L4), from SEED or the next seed
///   /scene        the objects really on the table (the truth; for you, not the robot)
///   /view         the robot's current view from the start pose
///   /help         this list
///   /quit         leave (also Ctrl-D)
///
/// Examples:
///   roep chat
///   roep chat --scenario scenarios/table_a1_2.toml --chain paper --speak
///   roep chat --backend http --base-url http://127.0.0.1:8080
#[derive(clap::Args, Debug)]
#[command(verbatim_doc_comment)]
pub struct Args {
    #[command(flatten)]
    pub scene: ScenePick,
    #[command(flatten)]
    pub session: SessionArgs,
}

const HELP: &str =
    "Ask: \"Is there a mug on the table?\"\n/new [SEED]  new scene   /scene  what is on the table   /view  the start view   /help   /quit";

pub fn run(args: Args) -> anyhow::Result<()> {
    let catalog = roep_sim::Catalog::embedded();
    let mut picked = args.scene.pick(catalog)?;
    let mut seed = args.scene.seed;
    let senses = args.session.senses(catalog)?;
    let pool = senses.renderers.as_ref().context("chat renders every view")?;
    let runner = args.session.runner(catalog, &senses, true)?;
    println!("roep chat: {} ({}). {HELP}", picked.title, args.session.policy);
    let mut recording = match &args.session.record {
        Some(path) => Some((super::narrate::open_recording(path)?, path.clone())),
        None => None,
    };
    let mut traces = match &args.session.traces {
        Some(path) => {
            let file = std::fs::File::create(path).with_context(|| format!("creating the trace file {}", path.display()))?;
            Some((std::io::BufWriter::new(file), path.clone()))
        }
        None => None,
    };
    let mut out = Outputs { recording: &mut recording, traces: &mut traces };
    let outcome = session(&args, catalog, &runner, pool, &mut picked, &mut seed, &mut out);
    if let Some((rec, path)) = recording {
        super::narrate::finish_recording(rec, &path, false)?;
    }
    outcome
}

/// Where each answered question is written besides the terminal.
struct Outputs<'a> {
    recording: &'a mut Option<(roep_record::EpisodeRecorder, std::path::PathBuf)>,
    traces: &'a mut Option<(std::io::BufWriter<std::fs::File>, std::path::PathBuf)>,
}

/// The conversation, until /quit or the end of input.
fn session<'c>(
    args: &Args,
    catalog: &'c roep_sim::Catalog,
    runner: &super::narrate::Runner<'c>,
    pool: &roep_render::RendererPool<'_>,
    picked: &mut super::scene_pick::Picked,
    seed: &mut u64,
    out: &mut Outputs<'_>,
) -> anyhow::Result<()> {
    let stdin = std::io::stdin();
    let mut asked = 0u64;
    // What a trace line names as the scene's source: the scenario file until /new.
    let mut source = match &args.scene.scenario {
        Some(p) => p.display().to_string(),
        None => picked.title.clone(),
    };
    loop {
        print!("\nyou> ");
        std::io::stdout().flush().ok();
        // Bytes, not a String: one line of invalid UTF-8 is a question with replacement
        // characters, not the end of the session. A line is 4 KiB at most.
        let mut raw = Vec::new();
        if stdin.lock().take(4096).read_until(b'\n', &mut raw)? == 0 {
            println!();
            return Ok(());
        }
        let text: String = String::from_utf8_lossy(&raw).chars().filter(|c| !c.is_control() || *c == '\n').collect();
        let line = text.trim();
        if line.is_empty() {
            continue;
        }
        let mut words = line.split_whitespace();
        match words.next().unwrap_or("") {
            "/quit" | "/exit" => return Ok(()),
            "/help" => println!("{HELP}"),
            "/new" => {
                *seed = match words.next() {
                    Some(s) => match super::common::parse_seed(s) {
                        Ok(v) => v,
                        Err(e) => {
                            println!("/new {s}: {e}");
                            continue;
                        }
                    },
                    None => seed.wrapping_add(1),
                };
                *picked = generated(catalog, *seed, Level::L4, 0)?;
                source = picked.title.clone();
                println!("New scene: {}", picked.title);
            }
            "/scene" => {
                let names: Vec<String> = picked.scene.objects.iter().map(|o| catalog.get(o.id).phrase.clone()).collect();
                println!("On the table (the robot does not get this): {}", names.join(", "));
            }
            "/view" => {
                let trace_dir = args.session.views.join("chat-start.png");
                let mut r = pool.take()?;
                let prepared = r.prepare(&picked.scene)?;
                let cam = roep_sim::world::Camera::of_pose(roep_sim::world::PoseIndex::START, roep_sim::world::CameraModel::default());
                let f = r.render(&prepared, &cam)?;
                std::fs::create_dir_all(&args.session.views).ok();
                roep_render::image::write_rgb(&trace_dir, f.width, f.height, &f.rgb)?;
                println!("Start view: {}", trace_dir.display());
                preview(&trace_dir);
            }
            w if w.starts_with('/') => println!("unknown command {w}. {HELP}"),
            _ => {
                let question = Question::new(line);
                if let Err(why) = question.answerable(catalog) {
                    println!("robot> {why}");
                    continue;
                }
                asked += 1;
                match runner.run(&picked.scene, &question, &format!("chat-{asked:03}-"), asked) {
                    Ok(t) => {
                        println!("robot> {} (after {} move(s))", spoken(t.answer), t.moves);
                        let truth = super::narrate::scene_truth(catalog, &picked.scene, &question);
                        if let Some((rec, path)) = out.recording.as_mut() {
                            let scene = Some(roep_record::SceneMarkers::new(catalog, &picked.scene));
                            let info = roep_record::EpisodeInfo { label: format!("question {asked}"), truth, scene };
                            rec.add(&t, &info).with_context(|| format!("recording to {}", path.display()))?;
                        }
                        if let Some((file, path)) = out.traces.as_mut() {
                            // Flushed per question: a session ended by a signal keeps what it answered.
                            let line = super::narrate::trace_line(&source, picked, &question, truth, &t)?;
                            writeln!(file, "{line}")
                                .and_then(|()| file.flush())
                                .with_context(|| format!("writing the trace to {}", path.display()))?;
                        }
                    }
                    Err(e) => println!("robot> something went wrong: {e:#}"),
                }
            }
        }
    }
}

/// An answer as the robot says it: "Yes.", "No." or the count.
fn spoken(a: roep_agent::Answer) -> String {
    match a {
        roep_agent::Answer::Exists(true) => "Yes.".into(),
        roep_agent::Answer::Exists(false) => "No.".into(),
        roep_agent::Answer::Count(n) => format!("{n}."),
    }
}
