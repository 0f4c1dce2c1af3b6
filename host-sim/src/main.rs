//! `host-sim`: run the closed loop on the built-in scenario and report its accuracy.

use std::process::ExitCode;

use clap::{Args, Parser, Subcommand};

use controller_core::Method;
use host_sim::analysis::report::{grid, grid_markdown, table};
use host_sim::analysis::sweep::{Axis, Metric, sweep, write as write_sweep};
use host_sim::closed_loop::hil;
use host_sim::closed_loop::sim::simulate;
use host_sim::scenarios::names::Named;
use host_sim::scenarios::scenario::{BUILT_IN, Scenario};
use host_sim::scenarios::scenario_file;
use rcm_host::qemu;
use rcm_host::session::LinkKind;

/// Closed-loop simulator for the RCM-constrained path-following controller.
#[derive(Debug, Parser)]
#[command(version, about, args_conflicts_with_subcommands = true)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    run: RunArgs,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the closed loop once (the default when no command is given).
    Run(RunArgs),
    /// Host-in-the-loop: the same closed loop against the firmware binary, under QEMU
    /// (`--qemu`) or on a board (`--serial PORT`).
    Hil(HilArgs),
    /// Run both methods over Ts ∈ {0.1, 0.01, 0.001} s × v_tissue ∈ {1, 5, 10} mm/s and
    /// print the README's Markdown table.
    Table {
        /// Print the reports as a JSON array instead.
        #[arg(long)]
        json: bool,
    },
    /// Built-in scenarios: list them, or print one as a file to start from.
    #[command(subcommand)]
    Scenario(ScenarioCommand),
    /// Run a scenario over a grid of two parameters in parallel; write the grid as CSV
    /// and a heatmap.
    Sweep(SweepArgs),
    /// The soak: 10^6 control periods through the firmware over faulty links, with
    /// random device resets, session restarts and EStops; the invariants are checked
    /// every period (exit status 1 on any violation).
    Soak(SoakArgs),
    /// Link keys: make one, or write one as the raw key page a board is provisioned with.
    #[command(subcommand)]
    Key(KeyCommand),
    /// Be the device: the real firmware, in this process, on a TCP connection to a host
    /// (for testing a host written in another language without QEMU). It connects, sends
    /// `Ready`, serves one session with the serial link's framing and ends after the
    /// host's `Shutdown` or when the host closes the connection.
    Device(DeviceArgs),
    /// The fault campaign: loss and corruption from 0 to 30 % per direction, many
    /// seeds, serial and CAN; per cell, the runs that ended with the fault-free digest,
    /// that stopped safely (and why), and that moved on bad data (exit status 1 if any).
    Faults(FaultsArgs),
}

#[derive(Debug, Args)]
struct SoakArgs {
    /// Control periods in all.
    #[arg(long, default_value_t = 1_000_000)]
    periods: u64,
    /// Seed of every random choice.
    #[arg(long, default_value_t = 1, allow_negative_numbers = true)]
    seed: u64,
    /// Loss and corruption probability per message, each direction.
    #[arg(long, default_value_t = 0.05)]
    fault_probability: f64,
    /// Duplication probability per message, each direction.
    #[arg(long, default_value_t = 0.02)]
    duplicate_probability: f64,
    /// Host retries per request.
    #[arg(long, default_value_t = 10)]
    retries: u32,
    /// Chance per period of a device reset, of a session restart and of an EStop.
    #[arg(long, default_value_t = 1e-4)]
    event_probability: f64,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

fn run_soak(args: &SoakArgs) -> Result<(), Failure> {
    let each = rcm_host::faults::DirectionFaults {
        loss_probability: args.fault_probability,
        corrupt_probability: args.fault_probability,
        duplicate_probability: args.duplicate_probability,
    };
    let faults = rcm_host::faults::LinkFaults::symmetric(each, args.retries);
    faults.validate().map_err(|(field, what)| format!("{field}: {what}"))?;
    if !(0.0..0.1).contains(&args.event_probability) {
        return Err(format!("--event-probability {} must be in [0, 0.1)", args.event_probability).into());
    }
    let started = std::time::Instant::now();
    let r = host_sim::checks::soak::soak(&host_sim::checks::soak::SoakOptions {
        periods: args.periods,
        seed: args.seed,
        faults,
        reset_probability: args.event_probability,
        restart_probability: args.event_probability,
        estop_probability: args.event_probability,
    })
    .map_err(|e| Failure::Check(e.to_string()))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&r).map_err(|e| e.to_string())?);
    } else {
        println!(
            "soak: {} periods ({} moving) in {:.1} s; {} device boots, {} sessions opened ({} openings failed and were tried again), {} restarts refused with the tip inside, {} runs to the end, {} EStops, {} poses unanswered after every retry",
            r.periods,
            r.moving_periods,
            started.elapsed().as_secs_f64(),
            r.device_boots,
            r.sessions_opened,
            r.open_failures,
            r.restarts_refused_inside,
            r.runs_done,
            r.estops,
            r.poses_unanswered
        );
        let (h, d) = (&r.link_faults.host_to_device, &r.link_faults.device_to_host);
        println!(
            "  link faults: host -> device {} lost, {} damaged, {} duplicated; device -> host {} lost, {} damaged, {} duplicated; {} damaged frames accepted",
            h.lost,
            h.damaged,
            h.duplicated,
            d.lost,
            d.damaged,
            d.duplicated,
            h.escaped + d.escaped
        );
        println!("  invariant violations: {}", r.violations);
        for v in &r.first_violations {
            println!("    {v}");
        }
    }
    if r.violations > 0 {
        return Err(Failure::Check(format!("{} invariant violations", r.violations)));
    }
    Ok(())
}

#[derive(Debug, Args)]
struct DeviceArgs {
    /// The host to connect to, HOST:PORT (it listens, as for QEMU's UART).
    #[arg(long, value_name = "HOST:PORT")]
    connect: String,
    /// The device's link key: a file holding 64 hexadecimal characters. Else
    /// `RCM_LINK_KEY`; one of the two is required (the host must hold the same key).
    #[arg(long, value_name = "FILE")]
    key_file: Option<std::path::PathBuf>,
}

fn run_device(args: &DeviceArgs) -> Result<(), Failure> {
    let key = rcm_host::keys::given_key(args.key_file.as_deref())
        .map_err(|e| e.to_string())?
        .ok_or_else(|| format!("the device needs a link key: --key-file FILE or {}", rcm_host::keys::KEY_ENV))?;
    match rcm_host::device::connect_and_serve(&args.connect, key) {
        Ok(end) => {
            eprintln!("device: session ended ({end:?})");
            Ok(())
        }
        Err(e @ rcm_host::device::DeviceError::Connect { .. }) => Err(Failure::Input(e.to_string())),
        Err(e) => Err(Failure::Fault(e.to_string())),
    }
}

#[derive(Debug, Subcommand)]
enum KeyCommand {
    /// Print a fresh random key (64 hexadecimal characters): save it as a key file.
    New,
    /// Write a key file's key as the 32 raw bytes of a key page, to flash at the board's
    /// key address (STM32F446RE: 0x08060000).
    Bin {
        /// The key file.
        #[arg(long, value_name = "FILE")]
        key_file: std::path::PathBuf,
        /// Where to write the key page.
        #[arg(long, value_name = "FILE")]
        out: std::path::PathBuf,
    },
}

fn run_key(command: &KeyCommand) -> Result<(), String> {
    match command {
        KeyCommand::New => {
            println!("{}", rcm_host::keys::to_hex(&rcm_host::keys::random_key()));
            Ok(())
        }
        KeyCommand::Bin { key_file, out } => {
            let key = rcm_host::keys::read_key_file(key_file).map_err(|e| e.to_string())?;
            let io = |e: std::io::Error| format!("{}: {e}", out.display());
            let mut options = std::fs::OpenOptions::new();
            options.write(true).create(true).truncate(true);
            // The key page is the key: readable by its owner only.
            #[cfg(unix)]
            std::os::unix::fs::OpenOptionsExt::mode(&mut options, 0o600);
            std::io::Write::write_all(&mut options.open(out).map_err(io)?, key.bytes()).map_err(io)?;
            eprintln!("wrote {} (32 bytes)", out.display());
            Ok(())
        }
    }
}

#[derive(Debug, Args)]
struct FaultsArgs {
    /// A scenario file, or a built-in scenario's name (its link faults are replaced).
    #[arg(long, value_name = "FILE|NAME", default_value = "paper")]
    scenario: String,
    /// Loss and corruption probabilities, each level used for both, per direction.
    #[arg(long, value_delimiter = ',', default_value = "0,0.1,0.2,0.3")]
    levels: Vec<f64>,
    /// Duplication probability in each direction, every cell.
    #[arg(long, default_value_t = 0.02)]
    duplicate_probability: f64,
    /// Times the host re-sends a request that got no final reply.
    #[arg(long, default_value_t = 20)]
    retries: u32,
    /// Seeds 1..=N per cell.
    #[arg(long, default_value_t = 100)]
    seeds: u64,
    /// Print the cells as JSON instead of the Markdown table.
    #[arg(long)]
    json: bool,
}

fn run_faults(args: &FaultsArgs) -> Result<(), Failure> {
    let scenario = load_scenario(&args.scenario)?;
    if args.seeds == 0 || args.seeds > 10_000 {
        return Err(format!("--seeds {} must be between 1 and 10,000", args.seeds).into());
    }
    let campaign = host_sim::checks::campaign::Campaign {
        scenario,
        links: vec![LinkKind::Serial, LinkKind::Can],
        levels: args.levels.clone(),
        duplicate_probability: args.duplicate_probability,
        retries: args.retries,
        seeds: args.seeds,
    };
    // Every level checked as the scenario file would.
    for &p in args.levels.iter().chain([&args.duplicate_probability]) {
        let d = rcm_host::faults::DirectionFaults {
            loss_probability: p,
            corrupt_probability: p,
            duplicate_probability: 0.0,
        };
        rcm_host::faults::LinkFaults::symmetric(d, args.retries)
            .validate()
            .map_err(|(field, what)| format!("{p} as {field}: {what}"))?;
    }
    let cells = host_sim::checks::campaign::run(&campaign).map_err(|e| Failure::Input(e.to_string()))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&cells).map_err(|e| e.to_string())?);
    } else {
        print!("{}", host_sim::checks::campaign::markdown(&cells));
    }
    let bad: u64 = cells.iter().map(|c| c.motion_on_bad_data + c.crc_escapes).sum();
    if bad > 0 {
        return Err(Failure::Check(format!("{bad} runs moved on bad data or accepted a damaged frame")));
    }
    Ok(())
}

#[derive(Debug, Subcommand)]
enum ScenarioCommand {
    /// The built-in scenarios' names.
    List,
    /// Write a built-in scenario as a TOML file (to stdout), every field commented.
    Print {
        /// One of `host-sim scenario list`.
        name: String,
        /// Write the file here instead, a polyline's CSV named relative to it.
        #[arg(long, value_name = "FILE")]
        out: Option<std::path::PathBuf>,
    },
}

#[derive(Debug, Args)]
struct SweepArgs {
    /// A scenario file, or a built-in scenario's name.
    #[arg(long, value_name = "FILE|NAME", default_value = "paper")]
    scenario: String,
    /// x axis: NAME=START:END:COUNT; NAME is beta, v_tissue, lambda, gamma, ts,
    /// estimator_gain, position_noise, incision_amplitude or incision_frequency (SI units).
    #[arg(long, allow_hyphen_values = true)]
    x: Axis,
    /// y axis, as --x.
    #[arg(long, allow_hyphen_values = true)]
    y: Axis,
    /// What the heatmap shows.
    #[arg(long, value_enum, default_value = "path-rms")]
    metric: Metric,
    /// Directory for sweep.csv and the heatmap (SVG and PNG).
    #[arg(long, value_name = "DIR", default_value = "sweep-out")]
    out: std::path::PathBuf,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

/// A built-in scenario's name, or a scenario file.
fn load_scenario(name_or_file: &str) -> Result<Scenario, String> {
    if let Some(s) = Scenario::built_in(name_or_file) {
        return Ok(s);
    }
    let path = std::path::Path::new(name_or_file);
    if !path.exists() {
        return Err(format!("`{name_or_file}` is neither a built-in scenario ({}) nor a file", BUILT_IN.join(", ")));
    }
    scenario_file::load(path).map_err(|e| e.to_string())
}

fn run_sweep(args: &SweepArgs) -> Result<(), String> {
    let base = load_scenario(&args.scenario)?;
    host_sim::analysis::sweep::check_grid(&base, &args.x, &args.y).map_err(|e| e.to_string())?;
    let result = sweep(&base, &args.x, &args.y, args.metric, !args.quiet);
    let files = write_sweep(&args.out, &result).map_err(|e| e.to_string())?;
    let count = |w: &str| result.cells.iter().filter(|c| c.status.word() == w).count();
    println!(
        "sweep of `{}`: {} runs ({} ok, {} unfinished, {} diverged, {} fault, {} invalid) in {:.2} s wall time, {} threads",
        base.name,
        result.cells.len(),
        count("ok"),
        count("unfinished"),
        count("diverged"),
        count("fault"),
        count("invalid"),
        result.wall_s,
        rayon::current_num_threads()
    );
    println!("closed-loop steps: {} in all, {:.0} per second (in process)", result.steps, result.steps_per_s());
    for f in files {
        println!("wrote {}", f.display());
    }
    Ok(())
}

#[derive(Debug, Args)]
#[command(group(clap::ArgGroup::new("target").required(true).args(["qemu", "serial", "can"])))]
struct HilArgs {
    /// Run the emulated Cortex-M4F board (mps2-an386) under qemu-system-arm.
    #[arg(long)]
    qemu: bool,
    /// The firmware ELF to run under QEMU (default: build it with cargo).
    #[arg(long, value_name = "PATH", requires = "qemu")]
    elf: Option<std::path::PathBuf>,
    /// A board on this serial port, e.g. /dev/ttyACM0.
    #[arg(long, value_name = "PORT")]
    serial: Option<String>,
    /// Baud rate of the serial port.
    #[arg(long, default_value_t = 115_200)]
    baud: u32,
    /// A board on this Linux SocketCAN interface, e.g. can0 (classic CAN; the board's
    /// `stm32f4-can` build). Bring it up first: `ip link set can0 up type can bitrate 500000`.
    #[arg(long, value_name = "IFACE")]
    can: Option<String>,
    /// lockstep: one twist per pose, bit for bit; free-running: the device's own timer
    /// paces the control steps and the host runs the plant in real time.
    #[arg(long, value_parser = by_name::<protocol::Mode>(), default_value = "lockstep")]
    mode: protocol::Mode,
    /// Wait this long after the device is up before saying `Hello`, s (a board powered
    /// long before the host connects).
    #[arg(long, value_name = "SECONDS", default_value_t = 0.0)]
    connect_after_s: f64,
    #[command(flatten)]
    scenario: ScenarioArgs,
}

/// What scenario is run, with what changes, and how the result is printed (shared by
/// `run` and `hil`).
#[derive(Debug, Args)]
struct ScenarioArgs {
    /// A scenario file (TOML, see `host-sim scenario print paper`), or a built-in
    /// scenario's name.
    #[arg(long, value_name = "FILE|NAME", default_value = "paper")]
    scenario: String,
    /// Control laws (default: the scenario's).
    #[arg(long, value_parser = by_name::<Method>())]
    method: Option<Method>,
    /// Seed of the tracker's noise (default: the scenario's), 0 to 2^64 − 1.
    #[arg(long, allow_negative_numbers = true)]
    seed: Option<u64>,
    /// Control period, s.
    #[arg(long, value_name = "SECONDS", allow_negative_numbers = true)]
    ts: Option<f32>,
    /// Tip speed along the tissue, m/s.
    #[arg(long, value_name = "M_PER_S", allow_negative_numbers = true)]
    v_tissue: Option<f32>,
    /// Ask for the retraction at this simulated time, s (or at the end of the path if
    /// that comes first); the run ends when the tip is outside R by the clearance.
    #[arg(long, value_name = "SECONDS", allow_negative_numbers = true)]
    retract_at_s: Option<f64>,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    json: bool,
    /// The in-process device's clock reads this much when the host's reads 0, s
    /// (`--link serial|can|canfd`: a board that booted long before the host).
    #[arg(long, value_name = "SECONDS", default_value_t = 0.0)]
    device_clock_offset_s: f64,
    /// The in-process device's clock runs this much faster than the host's, ppm
    /// (negative: slower).
    #[arg(long, value_name = "PPM", default_value_t = 0.0, allow_negative_numbers = true)]
    device_clock_drift_ppm: f64,
    /// The link key: a file holding 64 hexadecimal characters (`host-sim key new`).
    /// Else `RCM_LINK_KEY`; else, where host-sim provisions the device itself (in
    /// process, QEMU), a fresh random key.
    #[arg(long, value_name = "FILE")]
    key_file: Option<std::path::PathBuf>,
}

impl ScenarioArgs {
    fn scenario(&self) -> Result<Scenario, String> {
        let mut s = load_scenario(&self.scenario)?.with(self.method, self.ts, self.v_tissue);
        if let Some(seed) = self.seed {
            s.seed = seed;
        }
        if let Some(t) = self.retract_at_s {
            if !(t.is_finite() && t >= 0.0 && t <= s.max_duration_s) {
                return Err(format!(
                    "--retract-at-s {t} must be a time in [0, {}] s (the scenario's max_duration_s)",
                    s.max_duration_s
                ));
            }
            s.retract_at_s = Some(t);
        }
        if !(0.0..=1e9).contains(&self.device_clock_offset_s) {
            return Err(format!("--device-clock-offset-s {} must be between 0 and 1e9 s", self.device_clock_offset_s));
        }
        if !(-1e4..=1e4).contains(&self.device_clock_drift_ppm) {
            return Err(format!("--device-clock-drift-ppm {} must be within ±10,000 ppm", self.device_clock_drift_ppm));
        }
        s.device_clock = rcm_host::session::DeviceClock {
            offset_us: (self.device_clock_offset_s * 1e6).round() as u64,
            drift_ppm: self.device_clock_drift_ppm,
        };
        s.link_key = rcm_host::keys::given_key(self.key_file.as_deref()).map_err(|e| e.to_string())?;
        // The options checked with the scenario, before anything is built or run (a
        // `hil --qemu --ts 0` used to build and boot the firmware first).
        s.config.validate().map_err(|e| format!("invalid configuration: {e}"))?;
        Ok(s)
    }
}

fn run_hil(args: &HilArgs) -> Result<(), Failure> {
    let scenario = args.scenario.scenario()?;
    if !(args.connect_after_s >= 0.0 && args.connect_after_s <= 3600.0) {
        return Err(format!("--connect-after-s {} must be between 0 and 3600 s", args.connect_after_s).into());
    }
    let options = hil::HilOptions {
        mode: args.mode,
        connect_after: std::time::Duration::from_secs_f64(args.connect_after_s),
        key: scenario.link_key.clone(),
    };
    let report = if let Some(port) = &args.serial {
        hil::run_serial(&scenario, port, args.baud, options)
    } else if let Some(interface) = &args.can {
        hil::run_socketcan(&scenario, interface, options)
    } else {
        let elf = match &args.elf {
            Some(p) if !p.is_file() => {
                return Err(Failure::Input(format!("--elf {}: no such file", p.display())));
            }
            Some(p) => p.clone(),
            None => qemu::build_qemu_firmware("board-mps2-an386", &qemu::workspace_root().join("target"))
                .map_err(|e| e.to_string())?,
        };
        hil::run_qemu(&scenario, &elf, options)
    }
    .map_err(|e| Failure::Fault(e.to_string()))?;
    if args.scenario.json {
        println!("{}", serde_json::to_string_pretty(&report).map_err(|e| e.to_string())?);
    } else {
        print!("{}", table(&report.run));
        let d = &report.device;
        println!("  device: {:.0} round trips/s", d.round_trips_per_s);
        println!(
            "  step cost (Telemetry.step_cycles): approach mean {:.0} max {:.0}, insertion mean {:.0} max {:.0}",
            d.step_cycles_approach.mean,
            d.step_cycles_approach.max,
            d.step_cycles_insertion.mean,
            d.step_cycles_insertion.max
        );
        if let (Some(used), Some(size)) = (report.stack_used_bytes, report.stack_size_bytes) {
            println!("  stack: {used} of {size} bytes used");
        }
        println!("  mode: {}", report.mode);
        if let Some(p) = &report.device_period_us {
            println!(
                "  device control period: {} intervals, mean {:.3} µs, worst |interval − Ts| {:.3} µs",
                p.count, p.mean, p.max_abs_error
            );
        }
        if let Some(l) = &report.pose_to_twist_us {
            println!(
                "  pose → twist latency (device clock): {} poses, mean {:.3} µs, max {:.3} µs",
                l.count, l.mean, l.max_abs_error
            );
        }
        if let Some(b) = &report.board {
            println!(
                "  link: {} receive overruns, {} replies dropped (TX queue full), {} control overruns",
                b.rx_overruns, b.tx_frames_dropped, b.control_overruns
            );
        }
        if let Some(code) = report.exit_code {
            println!("  firmware exit status: {code}");
        }
    }
    outcome(&report.run, scenario.max_duration_s)
}

#[derive(Debug, Args)]
struct RunArgs {
    /// How the controller is reached (default: the scenario's).
    #[arg(long, value_parser = by_name::<LinkKind>())]
    link: Option<LinkKind>,
    /// Write the time series (CSV), the poses sent (poses.csv), the report (JSON) and the
    /// figures (SVG, PNG) here.
    #[arg(long, value_name = "DIR")]
    out: Option<std::path::PathBuf>,
    /// Write every pose the controller was given, exactly as sent, to this CSV file (as
    /// `--out`'s poses.csv, without the rest): replayed to a device in lockstep they give
    /// the run's `twist_digest`.
    #[arg(long, value_name = "FILE")]
    poses_out: Option<std::path::PathBuf>,
    #[command(flatten)]
    scenario: ScenarioArgs,
}

/// A parser of the names of a [`Named`] choice, each with its line of help.
fn by_name<T: Named + Send + Sync>() -> impl clap::builder::TypedValueParser<Value = T> {
    let values = T::NAMES.iter().map(|(_, name, help)| clap::builder::PossibleValue::new(*name).help(*help));
    clap::builder::TypedValueParser::map(clap::builder::PossibleValuesParser::new(values), |name| {
        T::from_name(&name).unwrap_or_else(|| unreachable!("clap took only these names"))
    })
}

/// Why a command failed, and the exit status it gives (README, "Exit status").
#[derive(Debug)]
enum Failure {
    /// 1: a check the command makes failed (the fault campaign, the soak).
    Check(String),
    /// 2: bad input: an argument, a scenario file, a path, a file that cannot be written.
    Input(String),
    /// 3: the run did not reach the end (out of time, or stalled).
    Unfinished(String),
    /// 4: the run stopped on a fault (the controller or the device refused to go on).
    Fault(String),
}

impl From<String> for Failure {
    fn from(e: String) -> Self {
        Self::Input(e)
    }
}

impl Failure {
    fn code(&self) -> u8 {
        match self {
            Self::Check(_) => 1,
            Self::Input(_) => 2,
            Self::Unfinished(_) => 3,
            Self::Fault(_) => 4,
        }
    }

    fn message(&self) -> &str {
        match self {
            Self::Check(m) | Self::Input(m) | Self::Unfinished(m) | Self::Fault(m) => m,
        }
    }
}

/// The failure a finished run's outcome is, if any.
fn outcome(run: &host_sim::closed_loop::sim::RunReport, max_duration_s: f64) -> Result<(), Failure> {
    use host_sim::closed_loop::sim::Outcome;
    match run.outcome {
        Outcome::Reached => Ok(()),
        Outcome::Unfinished => Err(Failure::Unfinished(format!(
            "the run did not reach the end of the path in max_duration_s = {max_duration_s} s"
        ))),
        Outcome::Stalled => Err(Failure::Unfinished(run.stalled.clone().unwrap_or_default())),
        Outcome::Fault => {
            Err(Failure::Fault(format!("the run stopped on a fault: {}", run.fault.as_deref().unwrap_or_default())))
        }
    }
}

fn run_once(args: &RunArgs) -> Result<(), Failure> {
    let scenario = args.scenario.scenario()?;
    let link = args.link.unwrap_or(scenario.link);
    if link == LinkKind::Direct && !scenario.link_faults.is_none() {
        return Err(Failure::Input(format!(
            "scenario `{}` injects link faults, which need a device behind a link: --link serial, can or canfd",
            scenario.name
        )));
    }
    // Before the run, so that a bad directory is not found out after it.
    if let Some(dir) = &args.out {
        std::fs::create_dir_all(dir).map_err(|e| format!("--out {}: {e}", dir.display()))?;
    }
    let out = simulate(&scenario, link, args.out.is_some() || args.poses_out.is_some()).map_err(|e| e.to_string())?;
    let report = &out.report;
    if args.scenario.json {
        println!("{}", serde_json::to_string_pretty(report).map_err(|e| e.to_string())?);
    } else {
        print!("{}", table(report));
    }
    if let Some(dir) = &args.out {
        for f in host_sim::analysis::output::write_run(dir, &out).map_err(|e| e.to_string())? {
            eprintln!("wrote {}", f.display());
        }
    }
    if let Some(file) = &args.poses_out {
        host_sim::analysis::output::write_poses(file, &out.poses)
            .map_err(|e| Failure::Input(format!("--poses-out {}: {e}", file.display())))?;
        eprintln!("wrote {} ({} poses)", file.display(), out.poses.len());
    }
    outcome(report, scenario.max_duration_s)
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if matches!(cli.command, None | Some(Command::Run(_) | Command::Hil(_))) {
        // A long run says where it is, once a second, on a terminal's stderr.
        host_sim::closed_loop::progress::show_on_terminal();
    }
    let result: Result<(), Failure> = match &cli.command {
        None => run_once(&cli.run),
        Some(Command::Run(args)) => run_once(args),
        Some(Command::Hil(args)) => run_hil(args),
        Some(Command::Scenario(ScenarioCommand::List)) => {
            for name in BUILT_IN {
                println!("{name}");
            }
            Ok(())
        }
        Some(Command::Scenario(ScenarioCommand::Print { name, out })) => match Scenario::built_in(name) {
            Some(s) => match out {
                None => {
                    print!("{}", scenario_file::to_toml(&s));
                    Ok(())
                }
                Some(file) => std::fs::write(file, scenario_file::to_toml_at(&s, file))
                    .map(|()| eprintln!("wrote {}", file.display()))
                    .map_err(|e| Failure::Input(format!("--out {}: {e}", file.display()))),
            },
            None => Err(Failure::Input(format!("no built-in scenario `{name}`: one of {}", BUILT_IN.join(", ")))),
        },
        Some(Command::Sweep(args)) => run_sweep(args).map_err(Failure::from),
        Some(Command::Faults(args)) => run_faults(args),
        Some(Command::Key(command)) => run_key(command).map_err(Failure::from),
        Some(Command::Device(args)) => run_device(args),
        Some(Command::Soak(args)) => run_soak(args),
        Some(Command::Table { json }) => grid()
            .map_err(|e| e.to_string())
            .and_then(|rows| {
                if *json {
                    println!("{}", serde_json::to_string_pretty(&rows).map_err(|e| e.to_string())?);
                } else {
                    print!("{}", grid_markdown(&rows));
                }
                Ok(())
            })
            .map_err(Failure::from),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", e.message());
            ExitCode::from(e.code())
        }
    }
}
