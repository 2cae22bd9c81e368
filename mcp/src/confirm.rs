//! The operator's gate (`roep mcp --confirm`): every motion waits for a `yes` typed on roep's
//! own terminal. The terminal is `/dev/tty`, never stdin or stdout: in stdio mode those are the
//! MCP channel, which the client controls.

use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, Read, Write};

/// Someone who says yes or no to a motion.
pub trait Operator {
    /// Asks about `motion`; `Ok(true)` only for a clear yes.
    fn confirm(&mut self, motion: &str) -> std::io::Result<bool>;
}

/// An operator on a line-based terminal: a prompt written to `out`, one line read from `input`.
pub struct Prompter<R, W> {
    input: R,
    out: W,
}

/// The longest answer line read; the rest of a longer line is left unread.
const MAX_ANSWER: u64 = 256;

impl<R: BufRead, W: Write> Prompter<R, W> {
    /// An operator reading `input` and prompting on `out`.
    pub fn new(input: R, out: W) -> Self {
        Prompter { input, out }
    }
}

impl Prompter<BufReader<File>, File> {
    /// The operator at this process's controlling terminal, `/dev/tty`.
    pub fn terminal() -> std::io::Result<Self> {
        let tty = OpenOptions::new().read(true).write(true).open("/dev/tty")?;
        let out = tty.try_clone()?;
        Ok(Prompter::new(BufReader::new(tty), out))
    }
}

impl<R: BufRead, W: Write> Operator for Prompter<R, W> {
    fn confirm(&mut self, motion: &str) -> std::io::Result<bool> {
        write!(self.out, "roep mcp: an MCP client asks to {motion}. Type yes to move, anything else to refuse: ")?;
        self.out.flush()?;
        let mut line = Vec::new();
        // End of input is a no: an operator who is gone has not agreed.
        (&mut self.input).take(MAX_ANSWER).read_until(b'\n', &mut line)?;
        let answer = String::from_utf8_lossy(&line).trim().to_ascii_lowercase();
        let yes = answer == "yes" || answer == "y";
        writeln!(self.out, "{}", if yes { "moving." } else { "refused." })?;
        Ok(yes)
    }
}

/// Whether motions need the operator's yes, and who gives it.
pub struct Gate<'a> {
    operator: Option<Box<dyn Operator + 'a>>,
}

impl<'a> Gate<'a> {
    /// Motions go ahead without asking.
    pub fn open() -> Self {
        Gate { operator: None }
    }

    /// Every motion waits for `operator`'s yes.
    pub fn ask(operator: Box<dyn Operator + 'a>) -> Self {
        Gate { operator: Some(operator) }
    }

    /// Whether motions wait for a yes.
    pub fn asks(&self) -> bool {
        self.operator.is_some()
    }

    /// `Ok(())` when `motion` may go ahead; `Err` with why not (a no, or a terminal that failed).
    pub fn pass(&mut self, motion: &str) -> Result<(), String> {
        let Some(op) = self.operator.as_mut() else { return Ok(()) };
        match op.confirm(motion) {
            Ok(true) => Ok(()),
            Ok(false) => Err(format!("no yes on roep's terminal for: {motion}")),
            Err(e) => Err(format!("roep's terminal could not be asked ({e}) about: {motion}")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn answer(typed: &str) -> (Result<(), String>, String) {
        let mut out = Vec::new();
        let r = {
            let mut gate = Gate::ask(Box::new(Prompter::new(typed.as_bytes(), &mut out)));
            gate.pass("rotate right from pose 0")
        };
        (r, String::from_utf8(out).unwrap())
    }

    #[test]
    fn only_a_yes_moves() {
        for yes in ["yes\n", "YES\n", " y \n", "yes"] {
            let (r, shown) = answer(yes);
            assert!(r.is_ok(), "{yes:?}");
            assert!(shown.contains("rotate right from pose 0") && shown.ends_with("moving.\n"), "{shown}");
        }
        for no in ["no\n", "\n", "", "yess\n", "yes please\n", &"y".repeat(1000)] {
            let (r, shown) = answer(no);
            assert!(r.is_err(), "{no:?}");
            assert!(shown.ends_with("refused.\n"), "{shown}");
        }
        assert!(Gate::open().pass("anything").is_ok());
    }
}
