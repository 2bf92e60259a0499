//! `imaginarium`: the command line of the Imaginarium layout system.

mod commands;

use clap::Parser;

/// Mesa's Vulkan device-select layer asks Wayland for a display at start-up, and libwayland prints
/// "error: XDG_RUNTIME_DIR is invalid or not set" twice per render context when the variable is
/// missing, as on headless servers. A private runtime folder keeps the first run's output clean.
fn give_headless_runs_a_runtime_dir() {
    if std::env::var_os("XDG_RUNTIME_DIR").is_some() {
        return;
    }
    let dir = std::env::temp_dir().join("imaginarium-runtime");
    if std::fs::create_dir_all(&dir).is_ok() {
        use std::os::unix::fs::PermissionsExt;
        let _ = std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700));
        // SAFETY: called first thing in `main`, before any other thread exists, so nothing can
        // read the environment concurrently.
        #[allow(unsafe_code)]
        unsafe {
            std::env::set_var("XDG_RUNTIME_DIR", &dir)
        };
    }
}

fn main() -> std::process::ExitCode {
    give_headless_runs_a_runtime_dir();
    let cli = commands::Cli::parse();
    let filter = tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| {
        tracing_subscriber::EnvFilter::new(
            "info,wgpu_core=warn,wgpu_hal=error,naga=warn,hnsw_rs=warn,anndists=warn,wgpu_hal::gles=off",
        )
    });
    let logs = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr);
    match cli.log_format {
        commands::LogFormat::Text => logs.init(),
        commands::LogFormat::Json => logs.json().with_current_span(true).init(),
    }
    match commands::run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
