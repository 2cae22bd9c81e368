//! Chat templates: the model's own Jinja template from the GGUF (`tokenizer.chat_template`),
//! rendered with minijinja the way Hugging Face's `apply_chat_template` does.

use crate::{LlmError, Message};
use minijinja::{context, Environment, Error, ErrorKind};

/// ChatML, the fallback when a model ships no template (SmolLM2 and Qwen use this format).
pub const CHATML_TEMPLATE: &str = "{% for message in messages %}{{ '<|im_start|>' + message['role'] + '\n' + message['content'] + '<|im_end|>' + '\n' }}{% endfor %}{% if add_generation_prompt %}{{ '<|im_start|>assistant\n' }}{% endif %}";

/// A compiled-on-demand chat template with the special tokens it may refer to.
#[derive(Clone, Debug)]
pub struct ChatTemplate {
    source: String,
    bos_token: String,
    eos_token: String,
}

fn environment() -> Environment<'static> {
    let mut env = Environment::new();
    // transformers renders with trim_blocks and lstrip_blocks on.
    env.set_trim_blocks(true);
    env.set_lstrip_blocks(true);
    env.add_function("raise_exception", |msg: String| -> Result<String, Error> { Err(Error::new(ErrorKind::InvalidOperation, msg)) });
    env
}

impl ChatTemplate {
    /// Checks that the template compiles.
    pub fn new(source: impl Into<String>, bos_token: impl Into<String>, eos_token: impl Into<String>) -> Result<Self, LlmError> {
        let t = Self { source: source.into(), bos_token: bos_token.into(), eos_token: eos_token.into() };
        let env = environment();
        env.template_from_str(&t.source).map_err(|e| LlmError::Template(format!("does not compile: {e}")))?;
        Ok(t)
    }

    /// ChatML.
    pub fn chatml() -> Self {
        Self { source: CHATML_TEMPLATE.to_string(), bos_token: String::new(), eos_token: "<|im_end|>".into() }
    }

    /// The template's Jinja source.
    pub fn source(&self) -> &str {
        &self.source
    }

    /// Renders the conversation; with `add_generation_prompt` an assistant turn is opened.
    pub fn render(&self, messages: &[Message], add_generation_prompt: bool) -> Result<String, LlmError> {
        let env = environment();
        let tmpl = env.template_from_str(&self.source).map_err(|e| LlmError::Template(format!("does not compile: {e}")))?;
        tmpl.render(context! {
            messages => messages,
            add_generation_prompt => add_generation_prompt,
            bos_token => self.bos_token,
            eos_token => self.eos_token,
        })
        .map_err(|e| LlmError::Template(format!("rendering failed: {e}")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chatml_renders_two_messages_and_opens_the_assistant_turn() {
        let out = ChatTemplate::chatml().render(&[Message::system("Be brief."), Message::user("Hi")], true).unwrap();
        assert_eq!(out, "<|im_start|>system\nBe brief.<|im_end|>\n<|im_start|>user\nHi<|im_end|>\n<|im_start|>assistant\n");
    }

    #[test]
    fn raise_exception_becomes_an_error() {
        let t = ChatTemplate::new("{{ raise_exception('no system role') }}", "", "").unwrap();
        let e = t.render(&[], false).unwrap_err();
        assert!(e.to_string().contains("no system role"), "{e}");
    }

    #[test]
    fn broken_template_is_rejected_at_construction() {
        assert!(ChatTemplate::new("{% for %}", "", "").is_err());
    }
}
