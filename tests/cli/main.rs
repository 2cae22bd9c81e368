//! End-to-end tests of the `roep` binary, one test executable (one link of the whole
//! dependency tree instead of one per file), a module per command family.

mod agent;
mod eval;
mod hardening;
mod mcp;
mod record;
mod rl;
mod ros2;
mod serve;
mod support;
mod vision;
