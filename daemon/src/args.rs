//! `epwd`'s command line as clap definitions in the library: the binary
//! parses them, and `epw manpages` and `epw completions` render them.

use crate::show::Format;
use clap::{Parser, Subcommand};
use std::path::PathBuf;

#[derive(Parser)]
#[command(name = "epwd", version = crate::provenance::LONG_VERSION, about = "epw drive controller: the scan-cycle service and its status commands")]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

pub const SOCKET: &str = "/run/epwd/epwd.sock";

#[derive(Subcommand)]
pub enum Command {
    /// Run the drive controller on a CAN interface (the systemd service).
    Run {
        /// The configuration file.
        #[arg(long, default_value = "/etc/epwd/epwd.toml")]
        config: PathBuf,
        /// Override `can.interface`.
        #[arg(long)]
        interface: Option<String>,
        /// Override `service.status_socket`.
        #[arg(long)]
        status_socket: Option<PathBuf>,
        /// Write every cycle (reference, estimate, command) to this CSV.
        #[arg(long)]
        trace: Option<PathBuf>,
    },
    /// Validate a configuration file and print the effective configuration.
    CheckConfig {
        /// The configuration file.
        file: PathBuf,
    },
    /// Show a running epwd's state, faults, counters and timing.
    ///
    /// `text` is a table; `json` the whole document; `openmetrics` and
    /// `prometheus` the metrics (for a fleet's monitoring; node_exporter's
    /// textfile collector reads the Prometheus form). Needs root or group
    /// epwd-status (or epwd-control).
    Status {
        /// The status socket.
        #[arg(long, default_value = SOCKET)]
        socket: PathBuf,
        /// text, json, openmetrics or prometheus.
        #[arg(long, value_enum, default_value = "text")]
        format: Format,
    },
    /// Change the drive profile of a running epwd (at standstill only).
    ///
    /// The names are `epwd status`'s profiles. Exit 0: changed; 1: refused
    /// (moving, no such profile, or the caller may not control the chair:
    /// root or group epwd-control).
    Profile {
        /// The profile's name.
        name: String,
        /// The status socket.
        #[arg(long, default_value = SOCKET)]
        socket: PathBuf,
        /// text or json.
        #[arg(long, value_enum, default_value = "text")]
        format: Format,
    },
    /// Pass driving to the attendant's joystick or back, at standstill
    ///
    /// Only at standstill.
    /// Exit 0: passed; 1: refused (moving, the receiving joystick silent or
    /// off centre, an autonomy driving, or the caller may not control the
    /// chair: root or group epwd-control).
    Control {
        /// Who drives from now: attendant or user.
        #[arg(value_enum)]
        who: ControlWho,
        /// The status socket.
        #[arg(long, default_value = SOCKET)]
        socket: PathBuf,
        /// text or json.
        #[arg(long, value_enum, default_value = "text")]
        format: Format,
    },
    /// Clear a latched fault (joystick at neutral, the cause gone).
    ///
    /// Needs root or group epwd-control.
    Reset {
        /// The status socket.
        #[arg(long, default_value = SOCKET)]
        socket: PathBuf,
        /// text or json.
        #[arg(long, value_enum, default_value = "text")]
        format: Format,
    },
    /// List the black-box fault log, each fault with its last cycles.
    ///
    /// Every fault with its time (ISO 8601, UTC), cause, the state it left
    /// and the last cycles before it (the rotated `.1` file first). Without
    /// --file it asks the running epwd (root or group epwd-status), and
    /// reads the config's `[service] fault_log` itself when none runs. A
    /// torn tail (power lost mid-write) is reported and skipped.
    Faults {
        /// Read this log file instead of asking epwd.
        #[arg(long)]
        file: Option<PathBuf>,
        /// The configuration naming the log (when no epwd runs).
        #[arg(long, default_value = "/etc/epwd/epwd.toml")]
        config: PathBuf,
        /// The status socket.
        #[arg(long, default_value = SOCKET)]
        socket: PathBuf,
        /// text, or json (one record per line, with its cycles).
        #[arg(long, value_enum, default_value = "text")]
        format: Format,
        /// The same as --format json.
        #[arg(long, hide = true)]
        json: bool,
    },
    /// Reload a running epwd's configuration, waiting until it is applied.
    ///
    /// The unit's ExecReload, so `systemctl reload` returns only once the
    /// change is in effect (the cycle applies it at standstill). Exit 0:
    /// applied; 1: refused (the file does not load, or the caller may not
    /// control the chair) or not applied within --wait-s (it still applies
    /// at the next standstill).
    Reload {
        /// The status socket.
        #[arg(long, default_value = SOCKET)]
        socket: PathBuf,
        /// How long to wait for standstill, s (0 to 3600).
        #[arg(long, default_value_t = crate::service::RELOAD_WAIT_S)]
        wait_s: f64,
        /// text or json.
        #[arg(long, value_enum, default_value = "text")]
        format: Format,
    },
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn help_gives_each_command_one_line() {
        let help = Cli::command().render_help().to_string();
        let commands: Vec<&str> = help.lines().skip_while(|l| !l.starts_with("Commands:")).skip(1).take_while(|l| !l.is_empty()).collect();
        assert!(commands.len() >= 8, "{help}");
        for l in &commands {
            // One sentence on one line (the long help, `epwd CMD --help`, has the rest).
            assert!(l.len() <= 90 && !l.contains(". ") && !l.ends_with('.'), "{l:?} in\n{help}");
        }
        // The long help keeps the details.
        let mut cmd = Cli::command();
        let faults = cmd.find_subcommand_mut("faults").unwrap().render_long_help().to_string();
        assert!(faults.contains("ISO 8601") && faults.contains("epwd-status"), "{faults}");
    }
}

/// Whose joystick drives (`epwd control`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ControlWho {
    /// The attendant's joystick module, at the back.
    Attendant,
    /// The user's own joystick.
    User,
}
