//! The process logger: `env_logger`, so `RUST_LOG` works as usual.

/// Installs the logger with `default_filter` where `RUST_LOG` is not set. A second call
/// (tests) leaves the first logger in place.
pub fn init(default_filter: &str) {
    let _ =
        env_logger::Builder::from_env(env_logger::Env::default().default_filter_or(default_filter))
            .try_init();
}
