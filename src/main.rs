//! The `rockstudy` command: a thin shell over the library.

use std::io::Read;
use std::process::ExitCode;
use std::sync::atomic::AtomicBool;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "rockstudy",
    version,
    about = "Freight-car rocking studies on jointed track"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a study spec (a file, or `-` for stdin) and print the result JSON on stdout.
    Run {
        /// Path of the spec JSON, or `-`.
        spec: String,
        /// Print the result's table as CSV instead of JSON.
        #[arg(long)]
        csv: bool,
    },
    /// Print the example specs (or one of them by name).
    Examples { name: Option<String> },
    /// Run the HTTP batch-study service (see docs/SERVICE.md).
    Serve(rockstudy::service::ServeArgs),
    /// Run a worker node on a shared PostgreSQL database: claims and runs studies and
    /// their chunks, serves no HTTP (see docs/SERVICE.md, "Scale-out").
    Worker(rockstudy::service::WorkerArgs),
    /// Probe a running service's /healthz (exit 0 when healthy); for container healthchecks.
    Healthcheck {
        /// Address of the service: IP:PORT or HOST:PORT.
        #[arg(
            long,
            env = "ROCKSTUDY_HEALTHCHECK_ADDR",
            default_value = "127.0.0.1:8080",
            value_name = "HOST:PORT"
        )]
        addr: String,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Run { spec, csv } => run(&spec, csv),
        Command::Examples { name } => examples(name.as_deref()),
        Command::Serve(args) => service(rockstudy::service::serve(args)),
        Command::Worker(args) => service(rockstudy::service::worker(args)),
        Command::Healthcheck { addr } => {
            let addr = match rockstudy::service::config::resolve_addr(&addr) {
                Ok(a) => a,
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::from(2);
                }
            };
            match rockstudy::service::healthcheck::probe(addr, "/healthz") {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("error: {e}");
                    ExitCode::from(1)
                }
            }
        }
    }
}

/// Run a service role on a multi-threaded runtime; bad settings exit 2, other failures 1.
fn service(
    role: impl std::future::Future<Output = Result<(), rockstudy::service::startup::StartupError>>,
) -> ExitCode {
    let runtime = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
    {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: cannot start the async runtime: {e}");
            return ExitCode::from(1);
        }
    };
    match runtime.block_on(role) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e @ rockstudy::service::startup::StartupError::Config(_)) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(1)
        }
    }
}

fn run(path: &str, csv: bool) -> ExitCode {
    let text = if path == "-" {
        let mut s = String::new();
        if let Err(e) = std::io::stdin().read_to_string(&mut s) {
            eprintln!("error: cannot read stdin: {e}");
            return ExitCode::from(2);
        }
        s
    } else {
        match std::fs::read_to_string(path) {
            Ok(s) => s,
            Err(e) => {
                eprintln!("error: cannot read {path}: {e}");
                return ExitCode::from(2);
            }
        }
    };
    // The same document the API takes: its name, tags and notes are labels, not inputs.
    let mut value: serde_json::Value = match serde_json::from_str(&text) {
        Ok(v) => v,
        Err(e) => {
            eprintln!("error: (spec): invalid JSON: {e}");
            return ExitCode::from(2);
        }
    };
    if let Err(errors) = rockstudy::service::meta::split_metadata(&mut value) {
        for f in errors {
            eprintln!("error: {}: {}", f.field, f.message);
        }
        return ExitCode::from(2);
    }
    let spec = match rockstudy::StudySpec::from_value(value) {
        Ok(s) => s,
        Err(e) => {
            for f in e.fields() {
                let field = if f.field.is_empty() {
                    "(spec)"
                } else {
                    &f.field
                };
                eprintln!("error: {field}: {}", f.message);
            }
            return ExitCode::from(2);
        }
    };
    if csv && !spec.has_table() {
        // Said before computing: the kind has no table whatever its result.
        eprintln!(
            "error: --csv: a `{}` study has no table; run it without --csv for its JSON",
            spec.kind()
        );
        return ExitCode::from(2);
    }
    let cancel = AtomicBool::new(false);
    let progress = |_done: u64, _total: u64| {};
    let ctx = rockstudy::study::RunContext {
        progress: &progress,
        cancel: &cancel,
    };
    match rockstudy::study::run(&spec, &ctx) {
        Ok(result) => {
            if let Some(w) = rockstudy::study::convergence_warning(&result) {
                eprintln!("warning: {w}");
            }
            for w in result
                .get("warnings")
                .and_then(serde_json::Value::as_array)
                .into_iter()
                .flatten()
                .filter_map(serde_json::Value::as_str)
            {
                eprintln!("warning: {w}");
            }
            if csv {
                match spec.table(&result) {
                    Ok(Some(t)) => out(&t),
                    Ok(None) => {
                        eprintln!("error: this result has no table");
                        return ExitCode::from(1);
                    }
                    Err(e) => {
                        eprintln!("error: {e}");
                        return ExitCode::from(1);
                    }
                }
            } else {
                out(&format!(
                    "{}\n",
                    serde_json::to_string_pretty(&result).unwrap_or_default()
                ));
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(1)
        }
    }
}

fn examples(name: Option<&str>) -> ExitCode {
    let all = rockstudy::study::examples();
    match name {
        Some(n) => match all.iter().find(|(k, _)| *k == n) {
            Some((_, v)) => {
                out(&format!(
                    "{}\n",
                    serde_json::to_string_pretty(v).unwrap_or_default()
                ));
                ExitCode::SUCCESS
            }
            None => {
                eprintln!(
                    "error: name: unknown example `{n}`; one of {}",
                    all.iter().map(|(k, _)| *k).collect::<Vec<_>>().join(", ")
                );
                ExitCode::from(2)
            }
        },
        None => {
            for (k, _) in &all {
                out(&format!("{k}\n"));
            }
            ExitCode::SUCCESS
        }
    }
}

/// Write to stdout; a closed pipe (`rockstudy run s.json | head`) is not an error.
fn out(text: &str) {
    use std::io::Write;
    let mut stdout = std::io::stdout().lock();
    if let Err(e) = stdout
        .write_all(text.as_bytes())
        .and_then(|()| stdout.flush())
    {
        if e.kind() != std::io::ErrorKind::BrokenPipe {
            eprintln!("error: cannot write the output: {e}");
        }
    }
}
