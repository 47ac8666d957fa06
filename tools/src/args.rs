//! The command lines of `epw` and `epw-plant`, as clap definitions in the
//! library, so that `epw manpages` and `epw completions` render them (and
//! `epwd`'s, [`epwd::args`]) from the very definitions the binaries parse.

use crate::sim;
use clap::{Parser, Subcommand, ValueEnum};
use std::path::PathBuf;

#[derive(Parser)]
#[command(name = "epw", version = epwd::provenance::LONG_VERSION, about = "epw tools: simulator, sweeps, console, commissioning, replay and bus tools")]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Which {
    OpenLoop,
    Clf,
    ClfObserver,
    All,
}

#[derive(Subcommand)]
pub enum Command {
    /// Run a scenario in simulated time and write its traces and figures.
    ///
    /// Run a scenario in simulated time (the scan cycle against the plant
    /// emulator over an in-memory bus) and write CSV traces, summary.json
    /// and the paper's figures.
    Simulate {
        /// The scenario file (config/scenarios/*.toml).
        #[arg(long)]
        scenario: PathBuf,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
        /// Which controller to run.
        #[arg(long, value_enum, default_value = "all")]
        controller: Which,
        /// Also write the simulated bus traffic as a candump log (simulated
        /// timestamps): this file for one controller, `<stem>-<controller>`
        /// beside it for several.
        #[arg(long)]
        candump: Option<PathBuf>,
        /// Unshaped references: each joystick move reaches the controllers
        /// as a raw step, as in the paper's runs (the scenario's `[shaping]
        /// enabled = false` does the same).
        #[arg(long)]
        no_shaping: bool,
        /// Also write each run as MCAP (`<controller>.mcap`: /odom, /joint_states,
        /// /wheel_command, and /can with --candump), for Foxglove or PlotJuggler.
        #[arg(long)]
        mcap: bool,
    },
    /// Run a sweep: many simulated cases, each checked against the invariants.
    ///
    /// Run a sweep: many simulated cases over a spec's space (plant, slope,
    /// controller, timeline, faults), each checked against the safety
    /// invariants; writes cases.csv, summary.json and the maps. Exit status
    /// 1 if any invariant was broken, 2 for a bad spec or flag.
    #[command(args_conflicts_with_subcommands = true)]
    Sweep {
        #[command(subcommand)]
        action: Option<SweepAction>,
        /// The spec (config/sweeps/*.toml).
        #[arg(long)]
        spec: Option<PathBuf>,
        /// Output directory.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Run only the cases i with i mod N = K (for a batch system's array job).
        #[arg(long)]
        shard: Option<sim::sweep::Shard>,
        /// Run one case alone: print its row; with --out, write its scenario there.
        #[arg(long)]
        case: Option<u64>,
        /// With --case and --out: also run the case with traces there, its CSV
        /// and an MCAP file beside it (`<controller>.csv`, `<controller>.mcap`).
        #[arg(long, requires_all = ["case", "out"])]
        mcap: bool,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
        /// Hold the whole sweep to these counts (config/sweeps/expected/*.toml):
        /// exit status 1 on any difference, 0 when they hold (even a known
        /// violation they list).
        #[arg(long, conflicts_with_all = ["shard", "case"])]
        expect: Option<PathBuf>,
        /// Write the counts this run made as an expectation file.
        #[arg(long, conflicts_with_all = ["shard", "case"])]
        write_expected: Option<PathBuf>,
    },
    /// Serve the simulator console (the paper's GUI, in a browser).
    ///
    /// Serve the simulator console (the paper's GUI, in a browser): the
    /// page's runs are the scan cycle against the plant emulator in
    /// simulated time, no CAN needed.
    Console {
        /// The address to serve on; loopback unless you mean otherwise.
        #[arg(long, default_value = "127.0.0.1:8080")]
        ui: std::net::SocketAddr,
        /// Where the console keeps its runs (default: a new private folder in the temp dir).
        #[arg(long)]
        data_dir: Option<PathBuf>,
    },
    /// Decode a candump log into one line per frame, names and units.
    ///
    /// Decode a candump log (`candump -l`/`-L` log format, or candump's
    /// default format) into one line per frame with names and units; CRC
    /// and alive-counter errors are flagged. Exit status 1 if any frame had
    /// a protection error, 2 if the file cannot be read.
    Decode {
        /// The log file, or `-` for standard input.
        #[arg(default_value = "-")]
        file: PathBuf,
        /// Also write one CSV per message into this directory.
        #[arg(long)]
        csv: Option<PathBuf>,
        /// Print only the summary counts, not every frame.
        #[arg(long)]
        quiet: bool,
    },
    /// Run the commissioning test program on the chair (blocks or floor).
    ///
    /// Run the commissioning test program on the chair (docs/commissioning.md):
    /// on blocks (drive wheels off the ground) or on the floor, within
    /// voltage, speed and distance limits, the supervisor active: any fault,
    /// emergency stop or joystick deflection ends it at once. Asks for
    /// confirmation before anything moves; records the bus as a candump log
    /// for `epw identify`. With `--simulate SCENARIO` it runs against the
    /// emulated chair of that scenario in the lockstep simulator instead.
    Commission {
        /// Where the chair is.
        #[arg(long, value_enum)]
        stage: crate::commission::Stage,
        /// The configuration (the cycle, the supervisor, and what epwd believes of the chair).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Override `can.interface`.
        #[arg(long)]
        interface: Option<String>,
        /// Run against this scenario's emulated chair (its `[plant]`) in simulated time, no CAN.
        #[arg(long, conflicts_with = "interface")]
        simulate: Option<PathBuf>,
        /// Output directory: commission-<stage>.log (candump) and commission-<stage>.json.
        #[arg(long)]
        out: PathBuf,
        /// Do not ask for confirmation (the chair is ready as the stage requires).
        #[arg(long)]
        yes: bool,
        /// Also write the recorded bus as MCAP (commission-<stage>.mcap, /can) beside the log.
        #[arg(long)]
        mcap: bool,
        /// The largest motor voltage applied, V (default: 12 on blocks, 8 on the floor).
        #[arg(long)]
        max_voltage_v: Option<f64>,
        /// A wheel faster than this ends the test, rad/s (default: 6 on blocks, 3.5 on the floor).
        #[arg(long)]
        max_speed_rad_s: Option<f64>,
        /// Travel further than this from the start ends the test, m (floor; default 2.5).
        #[arg(long)]
        max_distance_m: Option<f64>,
    },
    /// Identify a chair's parameters from `epw commission` logs.
    ///
    /// Identify a chair's parameters from `epw commission` logs: writes a
    /// commented `[params]` file with a 99 % interval for each value that
    /// `epwd check-config` accepts, and SVG plots of each fit.
    Identify {
        /// Logs, each on blocks or on the floor as its name says (`blocks`/`floor`).
        logs: Vec<PathBuf>,
        /// An on-blocks log, whatever its name.
        #[arg(long)]
        blocks: Vec<PathBuf>,
        /// An on-floor log, whatever its name.
        #[arg(long)]
        floor: Vec<PathBuf>,
        /// The configuration the logs were made with (the encoder's counts, the wheels' geometry).
        #[arg(long)]
        config: Option<PathBuf>,
        /// The parameters file to write.
        #[arg(long)]
        out: PathBuf,
        /// Also draw each fit against its measurement into this directory.
        #[arg(long)]
        plots: Option<PathBuf>,
    },
    /// Commission many random chairs in simulation and score the values.
    ///
    /// Commission many random chairs in simulation (every identified Table 1
    /// key drawn within ±spread, coarse to fine encoders, noisy offset
    /// currents, a battery with internal resistance, feedback jitter): each
    /// through the test program on blocks and on the floor and `identify`,
    /// each ending in a `[params]` file in OUT/chair-<i>; prints per key the
    /// error's median and worst and how often its 99 % interval held the
    /// truth, and writes OUT/chairs.csv. Exit status 2 for a bad flag, 1 if
    /// a chair could not be commissioned (each named, the rest summarised).
    CommissionSweep {
        /// How many chairs.
        #[arg(long, default_value_t = 200)]
        chairs: u64,
        /// The seed (chair i is drawn from it and i alone).
        #[arg(long, default_value_t = 24)]
        seed: u64,
        /// How far each key is drawn from Table 1 (0.4: ±40 %).
        #[arg(long, default_value_t = 0.4)]
        spread: f64,
        /// The feedback's jitter is drawn up to this, ms.
        #[arg(long, default_value_t = 1.0)]
        max_jitter_ms: f64,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
    },
    /// Replay a recorded drive through the scan cycle and compare commands.
    ///
    /// Feed a recorded candump log's inbound frames (joystick, feedback,
    /// inclinometer, stop) through the real scan cycle on the log's own
    /// periods and compare its VoltageCommands with the recorded ones: with
    /// the recording's configuration they agree exactly; with another, it
    /// reports where and by how much they differ. Exit status 0 when every
    /// command is identical, 1 when some differ, 2 for a bad file or flag.
    Replay {
        /// The candump log (`candump -l` or `-L`), from before epwd started.
        log: PathBuf,
        /// The configuration to replay with (default: the built-in defaults).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Write every differing cycle to this CSV (t_s, cycle, recorded and replayed volts and Enable).
        #[arg(long)]
        csv: Option<PathBuf>,
        /// Write the recorded bus (/can) and every differing cycle (/replay/difference) to this MCAP file.
        #[arg(long)]
        mcap: Option<PathBuf>,
        /// text, or json (the whole report with its provenance).
        #[arg(long, value_enum, default_value = "text")]
        format: epwd::show::Format,
    },
    /// Write the man pages of epwd, epw and epw-plant (one per subcommand).
    Manpages {
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
    },
    /// Print a shell completion script for epwd, epw or epw-plant.
    Completions {
        /// The shell.
        #[arg(value_enum)]
        shell: clap_complete::Shell,
        /// Which binary's.
        #[arg(long, default_value = "epw")]
        bin: String,
    },
    /// Print one frame in `cansend` syntax with a valid counter and CRC.
    ///
    /// Print one frame in `cansend` syntax (`010#...`) with a valid alive
    /// counter and CRC, from signal values: `epw encode Joystick Y=0.3`,
    /// `epw encode EmergencyStop Source=4 Reason=Button`. Signals not given
    /// are zero. `--list` shows every message and its signals.
    Encode {
        /// The message (its DBC name, any case).
        #[arg(required_unless_present = "list")]
        message: Option<String>,
        /// `Signal=value`: a number in the signal's unit, true/false, or a name of its value table.
        assignments: Vec<String>,
        /// The alive counter, 0..=14 (a receiver accepts a stream whose counter steps by 1 per frame, 14 to 0).
        #[arg(long, default_value_t = 0)]
        counter: u8,
        /// List the messages and their signals instead.
        #[arg(long, conflicts_with = "message")]
        list: bool,
    },
}

#[derive(Subcommand)]
pub enum SweepAction {
    /// Join shard outputs into one, equal to the unsharded sweep's.
    Merge {
        /// The spec the shards ran.
        #[arg(long)]
        spec: PathBuf,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
        /// The shards' output directories.
        #[arg(required = true)]
        shards: Vec<PathBuf>,
    },
}

/// `epw-plant`'s command line.
pub mod plant {
    use clap::{Parser, Subcommand};
    use std::net::SocketAddr;
    use std::path::PathBuf;

    #[derive(Parser)]
    #[command(name = "epw-plant", version = epwd::provenance::LONG_VERSION, about = "The emulated wheelchair (drive boards, chassis, joystick, tilt sensor) on a CAN interface")]
    pub struct Cli {
        #[command(subcommand)]
        pub command: Cmd,
    }

    #[derive(Subcommand)]
    pub enum Cmd {
        /// Play the chair on a CAN interface.
        Run {
            /// The CAN interface (e.g. vcan0).
            #[arg(long)]
            interface: String,
            /// Emulator settings (config/plant.toml).
            #[arg(long)]
            config: Option<PathBuf>,
            /// A scenario: parameters, ground, joystick timeline, disturbances, faults.
            #[arg(long)]
            scenario: Option<PathBuf>,
            /// Write the trace (the simulator's CSV columns) here.
            #[arg(long)]
            trace: Option<PathBuf>,
            /// The control socket (JSON lines): joystick, slope, disturbances, faults.
            #[arg(long)]
            control_socket: Option<PathBuf>,
            /// Exit when the scenario's duration has run.
            #[arg(long)]
            exit_at_end: bool,
            /// Run as fast as possible (no pacing; no real devices behave so, and
            /// epwd refuses such a feedback rate as implausible).
            #[arg(long)]
            free_run: bool,
            /// Stop after this many seconds of emulated time.
            #[arg(long)]
            duration_s: Option<f64>,
            /// Serve the simulator console here (live mode), e.g. 127.0.0.1:8080.
            #[arg(long)]
            ui: Option<SocketAddr>,
            /// Where the console keeps its recordings (default: a new folder in the temp dir).
            #[arg(long)]
            ui_data_dir: Option<PathBuf>,
            /// Run every console thread on this CPU (keep them off the real-time loop's).
            #[arg(long)]
            ui_cpu: Option<usize>,
        },
        /// Send one control command to a running epw-plant and print its reply.
        Ctl {
            /// The control socket.
            #[arg(long)]
            socket: PathBuf,
            /// The command as JSON, e.g. '{"cmd":"joystick","x":0,"y":1}'.
            json: String,
        },
    }
}
