//! The rule baselines by name. Each is a file in this directory implementing [`Policy`], and
//! one line of [`BUILTIN`] registers it: `--policy NAME` on every command, traces and replay then
//! know it.

use roep_sim::Catalog;
use serde::{Deserialize, Serialize};

use super::{Exhaustive, Ideal, Passive, Policy, RandomPolicy};

/// What a rule baseline may be told about the task when it is built.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct RuleOptions {
    /// How many objects the task can put on the table, when known (two in the thesis's
    /// generated levels; unknown for hand-written scenarios).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_objects: Option<usize>,
}

/// Builds a rule baseline for a catalog.
pub type RuleBuilder = for<'c> fn(&'c Catalog, RuleOptions) -> Box<dyn Policy + Send + 'c>;

/// One registered rule baseline.
#[derive(Clone, Copy)]
pub struct Rule {
    /// The name `--policy` takes and traces record.
    pub name: &'static str,
    /// One line for `--help` and error messages.
    pub about: &'static str,
    /// Builds the policy for a catalog and the task's options.
    pub build: RuleBuilder,
}

/// Every rule baseline roep ships, one line each.
pub const BUILTIN: &[Rule] = &[
    Rule { name: "passive", about: "answers from the first view without moving", build: |c, _| Box::new(Passive::new(c)) },
    Rule { name: "random", about: "one of the three actions uniformly at each step", build: |c, _| Box::new(RandomPolicy::new(c)) },
    Rule { name: "exhaustive", about: "circles the table six times, then answers", build: |c, _| Box::new(Exhaustive::new(c)) },
    Rule { name: "ideal", about: "table 5.2's rule with the catalog's sizes", build: |c, o| Box::new(Ideal::new(c, o.max_objects)) },
];

/// A set of rule baselines: [`BUILTIN`], plus any a caller registers with [`Rules::with`].
#[derive(Clone)]
pub struct Rules(Vec<Rule>);

impl Default for Rules {
    fn default() -> Self {
        Rules(BUILTIN.to_vec())
    }
}

impl Rules {
    /// This set and `rule` (replacing a rule of the same name).
    pub fn with(mut self, rule: Rule) -> Self {
        self.0.retain(|r| r.name != rule.name);
        self.0.push(rule);
        self
    }

    /// The rule registered as `name`.
    pub fn get(&self, name: &str) -> Option<&Rule> {
        self.0.iter().find(|r| r.name == name)
    }

    /// The registered names, in registration order.
    pub fn names(&self) -> Vec<&'static str> {
        self.0.iter().map(|r| r.name).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_builtin_rule_builds_under_its_own_name() {
        let c = Catalog::embedded();
        for r in BUILTIN {
            let p = (r.build)(c, RuleOptions::default());
            assert_eq!(p.name(), r.name);
            assert_eq!(p.spec().name(), r.name);
        }
        assert_eq!(Rules::default().names(), ["passive", "random", "exhaustive", "ideal"]);
    }
}
