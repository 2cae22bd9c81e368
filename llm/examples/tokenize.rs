//! Prints the embedded model's chat template, then the token ids of each argument.
//! `cargo run -p roep-llm --example tokenize -- "Hello world" "is there a mug?"`
use roep_llm::{EmbeddedBackend, EmbeddedConfig};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let backend = EmbeddedBackend::load(&EmbeddedConfig::default())?;
    println!("model: {}", backend.model_path().display());
    println!("template: {:?}", backend.template().source());
    for text in std::env::args().skip(1) {
        let ids = backend.tokenizer().encode(&text)?;
        println!("{text:?} -> {ids:?} -> {:?}", backend.tokenizer().decode(&ids));
    }
    Ok(())
}
