//! What the daemon says of itself: its state, fault, profile, battery
//! level and inhibits (DaemonStatus).

use super::*;

/// The daemon's status.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DaemonStatus {
    /// Alive counter.
    pub counter: u8,
    /// Supervisor state.
    pub state: SupervisorState,
    /// Active or latched fault.
    pub fault: FaultCode,
    /// Worst wake-up latency since the last status, µs (saturating).
    pub worst_latency_us: u16,
    /// Overruns since the last status (saturating at 255).
    pub overruns: u8,
    /// The active drive profile's position in the configured list.
    pub profile: u8,
    /// The battery's level.
    pub battery: BatteryLevel,
    /// What inhibits driving now.
    pub inhibit: InhibitFlags,
    /// The measured slope is beyond what the chair can climb (the
    /// capability envelope): uphill driving refused.
    pub beyond_envelope: bool,
    /// The user has handed driving to the autonomy command.
    pub autonomy_engaged: bool,
    /// The attendant's joystick drives.
    pub attendant_control: bool,
}

/// What inhibits driving, as `DaemonStatus` reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct InhibitFlags {
    /// The charger is connected.
    pub charger: bool,
    /// The seat is raised.
    pub seat_raised: bool,
    /// The external inhibit input is set.
    pub external: bool,
    /// The DriveInhibit frames stopped (or, where required, never came).
    pub silent: bool,
}

impl InhibitFlags {
    /// Whether any is set.
    pub fn any(&self) -> bool {
        self.charger || self.seat_raised || self.external || self.silent
    }

    /// The names of those set, for logs and `epwd status` (`"charger,seat"`;
    /// `""` for none).
    pub fn names(&self) -> impl Iterator<Item = &'static str> + '_ {
        [(self.charger, "charger"), (self.seat_raised, "seat-raised"), (self.external, "external"), (self.silent, "inhibit-input-silent")]
            .into_iter()
            .filter_map(|(on, n)| on.then_some(n))
    }
}

impl Default for DaemonStatus {
    fn default() -> Self {
        DaemonStatus {
            counter: 0,
            state: SupervisorState::Init,
            fault: FaultCode::None,
            worst_latency_us: 0,
            overruns: 0,
            profile: 0,
            battery: BatteryLevel::Unknown,
            inhibit: InhibitFlags::default(),
            beyond_envelope: false,
            autonomy_engaged: false,
            attendant_control: false,
        }
    }
}

impl DaemonStatus {
    /// The frame.
    pub fn encode(&self) -> Frame {
        Enc::new(&defs::DAEMON_STATUS)
            .put_raw(at::ST_STATE, self.state.code() as i64)
            .put_raw(at::ST_FAULT, self.fault.code() as i64)
            .put_raw(at::ST_LATENCY, self.worst_latency_us as i64)
            .put_raw(at::ST_OVERRUNS, self.overruns as i64)
            .put_raw(at::ST_PROFILE, self.profile.min(15) as i64)
            .put_raw(at::ST_BATTERY, self.battery.code() as i64)
            .flag(at::ST_INH_CHARGER, self.inhibit.charger)
            .flag(at::ST_INH_SEAT, self.inhibit.seat_raised)
            .flag(at::ST_INH_EXTERNAL, self.inhibit.external)
            .flag(at::ST_INH_SILENT, self.inhibit.silent)
            .flag(at::ST_BEYOND_ENVELOPE, self.beyond_envelope)
            .flag(at::ST_AUTONOMY, self.autonomy_engaged)
            .flag(at::ST_ATTENDANT, self.attendant_control)
            .finish(self.counter)
    }
    /// From a frame.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let d = Dec::new(&defs::DAEMON_STATUS, frame)?;
        Ok(DaemonStatus {
            counter: d.counter,
            state: d.code(at::ST_STATE, SupervisorState::from_code)?,
            fault: d.code(at::ST_FAULT, FaultCode::from_code)?,
            worst_latency_us: d.raw(at::ST_LATENCY) as u16,
            overruns: d.raw(at::ST_OVERRUNS) as u8,
            profile: d.raw(at::ST_PROFILE) as u8,
            battery: d.code(at::ST_BATTERY, BatteryLevel::from_code)?,
            inhibit: InhibitFlags {
                charger: d.flag(at::ST_INH_CHARGER),
                seat_raised: d.flag(at::ST_INH_SEAT),
                external: d.flag(at::ST_INH_EXTERNAL),
                silent: d.flag(at::ST_INH_SILENT),
            },
            beyond_envelope: d.flag(at::ST_BEYOND_ENVELOPE),
            autonomy_engaged: d.flag(at::ST_AUTONOMY),
            attendant_control: d.flag(at::ST_ATTENDANT),
        })
    }
}
