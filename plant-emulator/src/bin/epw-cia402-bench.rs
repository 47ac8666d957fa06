//! epw-cia402-bench: the emulator's two CiA 402 drives (nodes 2 and 3),
//! each on a wheel on a stand, on stdin and stdout, paced at 1 ms, so a
//! CANopen master no one here wrote (python-canopen, in
//! plant-emulator/tests/cia402_python.rs) can drive them.
//!
//! Lines in: `ID#HEX` (a frame both drives hear), `sync on|off` (the
//! bench's 1 ms SYNC producer), `pause` (freeze after the next period that
//! sent every PDO, and print the truth), `resume`,
//! `supply V`, `truth`, `quit`. Lines out: `ID#HEX` for every frame on the
//! bus (the drives' and the bench's SYNC), `truth NODE omega_rad_s
//! current_a position_rad supply_v` (what each drive sensed in its last
//! period), `paused`, and `refused: …` on stderr for a bad line (counted;
//! the count is printed at the end).
//!
//! Time is the bench's own: one period per 1 ms of wall clock, never two
//! in a row to catch up, so a slow machine slows the drives' time instead
//! of starving them of SYNCs. Each drive keeps its own time, so `pause`
//! can stop each right after the period in which it sent its every-10th
//! TPDO (their SYNC counts start when each is started, so they differ):
//! then every value its PDOs last carried was sensed in that one period.

use can_proto::Frame;
use can_proto::canopen::nmt;
use epw_plant::cia402::stand::{Stand, format_frame, parse_frame};
use std::io::{BufRead, Write};
use std::sync::mpsc;
use std::time::{Duration, Instant};

const DT_S: f64 = 1e-3;

struct Bench {
    stands: [Stand; 2],
    t_s: [f64; 2],
    frozen: [bool; 2],
    sync_on: bool,
    syncs: u64,
    pause_requested: bool,
    refused: u64,
    out: std::io::BufWriter<std::io::Stdout>,
}

impl Bench {
    fn send(&mut self, f: &Frame) {
        let _ = writeln!(self.out, "{}", format_frame(f));
    }

    fn hear(&mut self, f: &Frame) {
        for k in 0..2 {
            if !self.frozen[k] {
                self.stands[k].hear(f, self.t_s[k]);
            }
        }
        self.drain();
    }

    /// Sends what the drives put out; whether each sent its TPDO2.
    fn drain(&mut self) -> [bool; 2] {
        let mut frames = Vec::new();
        let mut full = [false; 2];
        for (k, s) in self.stands.iter_mut().enumerate() {
            let tpdo2 = can_proto::canopen::cob::tpdo(2, s.drive.node);
            full[k] = s.drive.outbox.iter().any(|f| f.id == tpdo2);
            frames.append(&mut s.drive.outbox);
        }
        // The drives hear each other (a heartbeat, an EMCY), as on a bus.
        for f in &frames {
            for k in 0..2 {
                if f.id & 0x7F != self.stands[k].drive.node as u16 && !self.frozen[k] {
                    self.stands[k].hear(f, self.t_s[k]);
                }
            }
            self.send(f);
        }
        full
    }

    fn truth(&mut self) {
        for k in 0..2 {
            let s = &self.stands[k];
            let line = format!(
                "truth {} {} {} {} {}",
                s.drive.node, s.sensed.omega_rad_s, s.sensed.current_a, s.sensed.position_rad, s.sensed.supply_v
            );
            let _ = writeln!(self.out, "{line}");
        }
    }

    /// One line of input; `false` to quit.
    fn line(&mut self, line: &str) -> bool {
        let words: Vec<&str> = line.split_whitespace().collect();
        match words.as_slice() {
            [] => {}
            ["quit"] => return false,
            ["sync", "on"] => self.sync_on = true,
            ["sync", "off"] => self.sync_on = false,
            ["pause"] => self.pause_requested = true,
            ["resume"] => {
                self.pause_requested = false;
                self.frozen = [false; 2];
            }
            ["truth"] => self.truth(),
            ["supply", v] => match v.parse::<f64>() {
                Ok(v) if v.is_finite() && v >= 0.0 => self.stands.iter_mut().for_each(|s| s.supply_v = v),
                _ => self.refuse(&format!("supply `{v}`: a voltage ≥ 0, V")),
            },
            [frame] if frame.contains('#') => match parse_frame(frame) {
                Ok(f) => self.hear(&f),
                Err(e) => self.refuse(&e),
            },
            _ => self.refuse(&format!("`{line}`: not ID#HEX, sync on|off, pause, resume, supply V, truth or quit")),
        }
        true
    }

    fn refuse(&mut self, why: &str) {
        self.refused += 1;
        eprintln!("refused: {why}");
    }

    fn period(&mut self) {
        if self.frozen == [true; 2] {
            return;
        }
        if self.sync_on {
            let f = nmt::sync();
            self.send(&f);
            self.hear(&f);
            self.syncs += 1;
        }
        for k in 0..2 {
            if !self.frozen[k] {
                self.stands[k].period(self.t_s[k], DT_S);
                self.t_s[k] += DT_S;
            }
        }
        let full = self.drain();
        if self.pause_requested {
            for ((frozen, stand), sent_all) in self.frozen.iter_mut().zip(&self.stands).zip(full) {
                // A drive that sends no PDOs (not started, no SYNC) stops at once.
                let silent = !self.sync_on || stand.drive.nmt != can_proto::canopen::nmt::NmtState::Operational;
                if sent_all || silent {
                    *frozen = true;
                }
            }
            if self.frozen == [true; 2] {
                self.pause_requested = false;
                let _ = writeln!(self.out, "paused");
                self.truth();
            }
        }
    }
}

fn main() {
    let (tx, rx) = mpsc::channel::<String>();
    std::thread::spawn(move || {
        for line in std::io::stdin().lock().lines() {
            match line {
                Ok(l) => {
                    if tx.send(l).is_err() {
                        break;
                    }
                }
                Err(e) => {
                    eprintln!("refused: stdin: {e}");
                    break;
                }
            }
        }
        let _ = tx.send("quit".into());
    });
    let mut b = Bench {
        stands: [Stand::new(can_proto::canopen::epw402::NODE_R), Stand::new(can_proto::canopen::epw402::NODE_L)],
        t_s: [0.0; 2],
        frozen: [false; 2],
        sync_on: false,
        syncs: 0,
        pause_requested: false,
        refused: 0,
        out: std::io::BufWriter::new(std::io::stdout()),
    };
    let start = Instant::now();
    let mut next = start;
    'run: loop {
        loop {
            match rx.try_recv() {
                Ok(l) => {
                    if !b.line(&l) {
                        break 'run;
                    }
                }
                Err(mpsc::TryRecvError::Empty) => break,
                Err(mpsc::TryRecvError::Disconnected) => break 'run,
            }
        }
        b.period();
        if b.out.flush().is_err() {
            break;
        }
        next += Duration::from_millis(1);
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        } else {
            next = now;
        }
    }
    let _ = b.out.flush();
    eprintln!("epw-cia402-bench: {:.3} s of drive time, {} SYNCs, {} lines refused", b.t_s[0], b.syncs, b.refused);
}
