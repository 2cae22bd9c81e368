//! `roep`: a robot that answers "Is there an X on the table?" by looking around.

mod cli;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "roep", version, about = "Robotic object existence prediction: an active-vision agent that looks around a table to answer yes/no questions", long_about = None)]
struct Cli {
    /// Log level filter (also RUST_LOG), e.g. `info` or `roep_agent=debug`.
    #[arg(long, global = true, default_value = "warn")]
    log: String,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Evaluate policies on generated levels and scenarios (table 5.4).
    Eval(cli::eval::Args),
    /// Show a generated or hand-written scene and what each pose sees.
    Scene(cli::scene::Args),
    Detect(cli::detect::Args),
    DetectEval(cli::detect_eval::Args),
    /// Drive moves with the simulated base, LiDAR and locomotion controller.
    Drive(cli::drive::Args),
    /// Train the RL baseline (section 5.5) with REINFORCE or PPO.
    Train(cli::train::Args),
    /// Render the robot's view (RGB, depth, instance mask) or a 12-pose contact sheet.
    Render(cli::render::Args),
    /// Write rendered views with COCO annotations for detector training.
    Dataset(cli::dataset::Args),
    /// Write training dialogues for roep's reasoning adapter (llm/train/).
    Dialogues(cli::dialogues::Args),
    /// Run the agent or the simulator as ROS 2 nodes over DDS.
    Ros2(cli::ros2::Args),
    /// Ask one question about a scene; the robot looks around and answers.
    Ask(cli::ask::Args),
    /// Chat with the robot about a scene.
    Chat(cli::chat::Args),
    /// Re-run recorded traces with the recorded model outputs; check the same actions follow.
    Replay(cli::replay::Args),
    /// Show the LLM prompts as the agent assembles them.
    Prompt(cli::prompt::Args),
    Mcp(cli::mcp::Args),
    /// Serve the robot in a browser: live episodes, a trace viewer, evaluations.
    Serve(cli::serve::Args),
}

fn main() -> std::process::ExitCode {
    // `roep scene | head` should end quietly, as other command-line tools do, not panic.
    #[cfg(unix)]
    // SAFETY: called first thing in main, before any thread exists; restores the default action.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = Cli::parse();
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        // RustDDS logs routine discovery events as warnings; keep them out unless asked for.
        .unwrap_or_else(|_| {
            tracing_subscriber::EnvFilter::new(if cli.log.contains("rustdds") {
                cli.log.clone()
            } else {
                format!("{},rustdds=error", cli.log)
            })
        });
    tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).init();
    let result: anyhow::Result<()> = match cli.command {
        Command::Eval(a) => cli::eval::run(a),
        Command::Scene(a) => cli::scene::run(a),
        Command::Detect(a) => cli::detect::run(a),
        Command::DetectEval(a) => cli::detect_eval::run(a),
        Command::Drive(a) => cli::drive::run(a),
        Command::Train(a) => cli::train::run(a),
        Command::Render(a) => cli::render::run(a),
        Command::Dataset(a) => cli::dataset::run(a),
        Command::Dialogues(a) => cli::dialogues::run(a),
        Command::Ros2(a) => cli::ros2::run(a),
        Command::Ask(a) => cli::ask::run(a),
        Command::Chat(a) => cli::chat::run(a),
        Command::Replay(a) => cli::replay::run(a),
        Command::Prompt(a) => cli::prompt::run(a),
        Command::Mcp(a) => cli::mcp::run(a),
        Command::Serve(a) => cli::serve::run(a),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => match e.downcast_ref::<cli::common::Exit>() {
            Some(cli::common::Exit(code)) => std::process::ExitCode::from(*code),
            None => {
                eprintln!("error: {e:#}");
                std::process::ExitCode::FAILURE
            }
        },
    }
}
