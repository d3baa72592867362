//! Command-line subcommands of the `sff_twin` binary.

pub mod simulate;
