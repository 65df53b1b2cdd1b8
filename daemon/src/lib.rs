//! The `wifiloc` daemon as a library: configuration, the pure scan-window core, the loop that
//! does the I/O, the status socket and its protocol, and the built-in demo. The binary's
//! subcommands (`src/cmd/`) are thin wrappers around these modules; tests and benches use them
//! directly.

pub mod channels;
pub mod config;
pub mod control;
pub mod daemon;
pub mod demo;
pub mod engine;
pub mod locate_engine;
pub mod logging;
pub mod proto;
pub mod publish;
pub mod reference;
pub mod report;
pub mod sim_source;
pub mod sources;
pub mod window;
