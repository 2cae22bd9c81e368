//! Episodes that finish out of order (parallel evaluation) written close to their order with
//! bounded memory.

use std::collections::BTreeMap;

/// A window of finished items waiting to be written in key order. An item is written once
/// every smaller key has been, or once more than `window` items wait (then the smallest goes:
/// a straggler is written late rather than holding the rest in memory). [`InOrder::drain`] at
/// the end writes what is left, in order.
#[derive(Debug)]
pub struct InOrder<T> {
    first: u64,
    next: u64,
    window: usize,
    pending: BTreeMap<u64, T>,
}

impl<T> InOrder<T> {
    /// Expects keys from `first` on; at most `window` items wait (at least one).
    pub fn new(first: u64, window: usize) -> Self {
        InOrder { first, next: first, window: window.max(1), pending: BTreeMap::new() }
    }

    /// Adds `item` under `key` and returns what can be written now, in order.
    pub fn push(&mut self, key: u64, item: T) -> Vec<T> {
        self.pending.insert(key, item);
        let mut out = Vec::new();
        while let Some((&k, _)) = self.pending.first_key_value() {
            if k > self.next && self.pending.len() <= self.window {
                break;
            }
            let (k, item) = self.pending.pop_first().expect("not empty");
            self.next = self.next.max(k + 1);
            out.push(item);
        }
        out
    }

    /// Everything still waiting, in key order; keys start again from the first (a new level).
    pub fn drain(&mut self) -> Vec<T> {
        self.next = self.first;
        std::mem::take(&mut self.pending).into_values().collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_in_order_and_lets_a_straggler_go_late() {
        let mut o = InOrder::new(0, 2);
        assert!(o.push(1, "b").is_empty());
        assert_eq!(o.push(0, "a"), vec!["a", "b"]);
        assert!(o.push(3, "d").is_empty());
        assert!(o.push(4, "e").is_empty());
        // Three wait for 2: the window is full, so the smallest goes, and what follows it in
        // order with it; the straggler is written when it comes.
        assert_eq!(o.push(5, "f"), vec!["d", "e", "f"]);
        assert_eq!(o.push(2, "c"), vec!["c"]);
        assert!(o.push(7, "h").is_empty());
        assert_eq!(o.drain(), vec!["h"]);
        assert_eq!(o.push(0, "x"), vec!["x"]);
    }
}
