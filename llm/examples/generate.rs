//! Streams the embedded model's answer to a user message, then prints speed.
//! `cargo run -p roep-llm --release --example generate -- "Is there a cup on the table?"`
use roep_llm::{CompletionRequest, EmbeddedBackend, EmbeddedConfig, LlmBackend, Message, Prompt};
use std::io::Write;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut backend = EmbeddedBackend::load(&EmbeddedConfig::default())?;
    for question in std::env::args().skip(1) {
        let req = CompletionRequest::new(Prompt::Chat(vec![Message::user(question)])).max_tokens(48);
        let out = backend.complete(&req, &mut |t| {
            print!("{t}");
            let _ = std::io::stdout().flush();
        })?;
        let t = backend.last_timing();
        println!(
            "\n[{} prompt tok at {:.1} tok/s, {} tok at {:.1} tok/s, {:?}]",
            t.prompt_tokens,
            t.prompt_tps(),
            out.completion_tokens,
            t.generation_tps(),
            out.finish
        );
    }
    Ok(())
}
