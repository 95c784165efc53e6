//! `fovea`: parse flags, set up logging, run the chosen subcommand.

use std::io::IsTerminal;
use std::process::ExitCode;

use clap::Parser;
use fovea::config::{Cli, Command, LogFormat, ServeArgs};
use fovea::http::{AppState, serve};
use tracing_subscriber::EnvFilter;

/// Keeps image-sized buffers in the heap between requests. By default glibc maps every block
/// above its (adaptive) mmap threshold afresh and returns freed heap tops to the kernel, so each
/// request faulted its buffers in again: 6 ms of a 16 ms Gaussian on a 2048² RGB image, half
/// of a median 5 on 2048² gray (measured through the service; jemalloc was slower still on the
/// median). Blocks up to 32 MiB (glibc's ceiling for the threshold) now come from the heap,
/// which is not trimmed, with 64 MiB of slack on each growth.
fn tune_allocator() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: `mallopt` only sets allocator parameters; it runs before any other thread exists.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
        libc::mallopt(libc::M_TOP_PAD, 64 << 20);
    }
}

fn main() -> ExitCode {
    tune_allocator();
    let cli = Cli::parse();
    match cli.command {
        Command::Openapi => {
            print!("{}", fovea::http::openapi::document_json());
            ExitCode::SUCCESS
        }
        Command::Loadtest(args) => runtime().block_on(fovea::loadtest::run(args)),
        Command::Serve(args) => run_serve(args),
        Command::Health(args) => match args.probe() {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("fovea health: {e}");
                ExitCode::FAILURE
            }
        },
    }
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .expect("tokio runtime")
}

fn run_serve(args: ServeArgs) -> ExitCode {
    let filter = EnvFilter::try_from_env("FOVEA_LOG").unwrap_or_else(|_| EnvFilter::new("info"));
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(std::io::stdout().is_terminal())
        .with_writer(std::io::stdout);
    match args.log_format {
        LogFormat::Json => builder.json().init(),
        LogFormat::Text => builder.init(),
    }
    let models = match &args.models {
        None => fovea::infer::Registry::builtin(),
        Some(dir) => match fovea::infer::Registry::with_dir(dir) {
            Ok(r) => r,
            Err(e) => {
                eprintln!("fovea: --models: {e}");
                return ExitCode::from(2);
            }
        },
    };
    let config = match args.service_config() {
        Ok(c) => c,
        Err(e) => {
            eprintln!("fovea: {e}");
            return ExitCode::from(2);
        }
    };
    runtime().block_on(async move {
        let names: Vec<&str> = models.iter().map(|m| m.name()).collect();
        tracing::info!(models = ?names, "models loaded");
        let state = AppState::with_models(config.clone(), models);
        let shutdown = shutdown_signal(state.clone());
        let listener = match tokio::net::TcpListener::bind(args.addr).await {
            Ok(l) => l,
            Err(e) => {
                eprintln!("fovea: cannot listen on {}: {e}", args.addr);
                return ExitCode::FAILURE;
            }
        };
        let addr = listener
            .local_addr()
            .map_or_else(|_| args.addr.to_string(), |a| a.to_string());
        if let Some(maddr) = args.metrics_addr {
            let ml = match tokio::net::TcpListener::bind(maddr).await {
                Ok(l) => l,
                Err(e) => {
                    eprintln!("fovea: cannot listen on {maddr} (--metrics-addr): {e}");
                    return ExitCode::FAILURE;
                }
            };
            let maddr = ml
                .local_addr()
                .map_or_else(|_| maddr.to_string(), |a| a.to_string());
            tracing::info!(metrics_addr = %maddr, "metrics on {maddr}");
            // Serves until the process ends (the runtime drops it after the main server).
            tokio::spawn(fovea::http::serve::serve_connections(
                ml,
                fovea::http::metrics_router(state.clone()),
                config.connections,
                std::future::pending::<()>(),
            ));
        }
        tracing::info!(
            addr = %addr,
            workers = config.pool.workers,
            queue = config.pool.queue,
            deadline_ms = config.deadline.as_millis() as u64,
            drain_delay_ms = config.drain_delay.as_millis() as u64,
            "listening on {addr}"
        );
        match serve(state, listener, shutdown).await {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("fovea: server error: {e}");
                ExitCode::FAILURE
            }
        }
    })
}

/// Resolves on Ctrl-C (SIGINT) or SIGTERM. SIGTERM is what orchestrators send: the service
/// then drains for its drain delay. Ctrl-C comes from a person at a terminal: no delay. The
/// handlers are installed when this is called (not when the future is first polled), so a
/// signal that comes right after the listener is up is not lost to the default action.
fn shutdown_signal(state: AppState) -> impl std::future::Future<Output = ()> {
    #[cfg(unix)]
    let term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).ok();
    let ctrl_c = tokio::signal::ctrl_c();
    async move {
        #[cfg(unix)]
        let term = async move {
            match term {
                Some(mut s) => {
                    s.recv().await;
                }
                None => std::future::pending::<()>().await,
            }
        };
        #[cfg(not(unix))]
        let term = std::future::pending::<()>();
        tokio::select! {
            _ = ctrl_c => state.skip_drain_delay(),
            () = term => {},
        }
    }
}
