//! The observation: the sonar's transfer, the READ IO MAPs of the plan, pipelined behind a
//! drive or one telegram at a time, and the one-sensor-at-a-time reference path.

use std::time::Duration;

use super::plan::{self, ObservationPlan};
use super::wire;
use super::{
    check_powers, missing_reply, Brick, BrickError, IoMapData, Observation, Tally, SONAR_TRANSFER,
};
use crate::link::LinkError;
use nxt_protocol::Request;

impl Brick {
    /// The sonar's no-reply LSWRITE `[02 42]`, rx 1: it starts the I²C transaction whose end
    /// latches the distance.
    fn sonar_lswrite(&self) -> Result<Vec<u8>, BrickError> {
        Ok(wire::ls_write(
            self.ports.sonar,
            &wire::SONAR_READ_DISTANCE,
            1,
            false,
        )?)
    }

    /// Send the sonar's LSWRITE on its own; returns when it was sent.
    fn begin_sonar(&mut self, tally: &mut Tally) -> Result<Duration, BrickError> {
        let t = self.sonar_lswrite()?;
        let t0 = self.clock.now();
        self.send(&t, Some(tally))?;
        Ok(t0)
    }

    /// Read the wheels, bumpers and sonar, the sonar's LSWRITE included. Pipelined, all in
    /// one write and one reply wait; otherwise in three, in the order
    /// [`Brick::finish_one_at_a_time`] gives.
    pub fn observe(&mut self) -> Result<Observation, BrickError> {
        self.observe_behind(Vec::new())
    }

    /// Drive as [`Brick::drive`] does and, when observations are pipelined, read every
    /// sensor right behind the two commands, in the same write: the reading as this action
    /// takes effect. `Ok(None)` without pipelining (a reading after the drive would cost
    /// three more round trips), and when the commands went out but the reading did not come
    /// back (a lost reply: the write itself went out).
    ///
    /// Why: the observation the action is chosen from is latched a sense-to-act gap before
    /// the drive takes effect (about 50 ms over Bluetooth), so a step measured from one
    /// observation to the next counts the previous action's last 50 ms as this one's: its
    /// wheel travel in the reward, its turn in s′. Read behind the drive, the step's window
    /// is the action's own 250 ms, as on the thesis's on-brick loop. In one write the two
    /// wheels also start one brick pass apart, not one link send (≥ 5 ms over Bluetooth).
    pub fn drive_and_sense(
        &mut self,
        left: i8,
        right: i8,
    ) -> Result<Option<Observation>, BrickError> {
        if !self.pipelined() {
            self.drive(left, right)?;
            return Ok(None);
        }
        check_powers(left, right)?;
        let tl = self.drive_telegram(self.ports.left_wheel, left, true)?;
        let tr = self.drive_telegram(self.ports.right_wheel, right, false)?;
        match self.observe_behind(vec![tl, tr]) {
            Ok(obs) => Ok(Some(obs)),
            Err(e @ BrickError::Link(LinkError::Timeout { .. })) => {
                tracing::debug!("the reading behind the drive did not come back: {e}");
                Ok(None)
            }
            Err(e) => Err(e),
        }
    }

    /// An observation whose write starts with `prefix` (a drive's commands, which have no
    /// reply).
    fn observe_behind(&mut self, prefix: Vec<Vec<u8>>) -> Result<Observation, BrickError> {
        let started = self.clock.now();
        let mut tally = Tally::default();
        let lsread = wire::query(Request::LsRead {
            port: self.ports.sonar,
        })?;
        let (datas, sonar) = if self.pipelined() {
            self.finish_pipelined(prefix, &lsread, &mut tally)?
        } else {
            self.finish_one_at_a_time(&lsread, &mut tally)?
        };
        let (sonar_cm, sonar_ok, sonar_late) = sonar;
        let picked = self.plan.pick(&datas)?;
        if picked.bumper_invalid {
            tracing::debug!("a bumper's data is marked invalid (just configured?)");
        }
        self.last_tacho = (picked.left_tacho, picked.right_tacho);
        Ok(Observation {
            left_bumper: picked.left_bumper,
            right_bumper: picked.right_bumper,
            sonar_cm,
            sonar_ok,
            left_tacho: picked.left_tacho,
            right_tacho: picked.right_tacho,
            exchanges: tally.exchanges,
            round_trips: tally.round_trips,
            started,
            elapsed: tally.busy,
            sonar_late,
        })
    }

    /// True when observations are pipelined: asked for ([`Brick::set_pipeline`]) and the
    /// link can ([`crate::link::Link::can_pipeline`]).
    pub fn pipelined(&self) -> bool {
        self.opts.pipeline && self.link.can_pipeline()
    }

    /// The pipelined finish: the sonar's LSWRITE, its padding, every READ IO MAP and the
    /// LSREAD in one write, one reply wait.
    ///
    /// Why one write and not the LSWRITE a head start ahead: two writes cross a Bluetooth
    /// link with independent 10–20 ms delays, so a head start had to cover the transfer plus
    /// that 10 ms jitter, and the sonar latched ≈11 ms before the reads did. That wait was
    /// sense-to-act gap (61 ms p50 over the bluetooth model, against 52 ms this way). Within
    /// one write the brick's own passes space the telegrams, which no link jitter changes.
    fn finish_pipelined(
        &mut self,
        prefix: Vec<Vec<u8>>,
        lsread: &Vec<u8>,
        tally: &mut Tally,
    ) -> Result<(Vec<Vec<u8>>, SonarRead), BrickError> {
        let batch_ls = self.opts.read_sonar.then_some(lsread);
        let (mut datas, first_ls) = self.read_io_maps_pipelined(prefix, batch_ls, tally)?;
        datas = self.fit_plan(datas, tally)?;
        let sonar = self.read_sonar_if_used(first_ls, lsread, tally)?;
        if self.opts.read_sonar {
            self.sonar_pad.note(sonar.2);
        }
        Ok((datas, sonar))
    }

    /// The finish read one at a time: the sonar's LSWRITE and the bumpers' read first, then
    /// the LSREAD that collects the distance, then the wheels' counts.
    ///
    /// Each read is a reply round trip (about 40 ms over Bluetooth), so the order decides
    /// how old each value is when the drive it decides reaches the brick; what changes
    /// fastest goes last. That is the wheels' counts: the reward is the wheels' travel from
    /// one observation to the next, so the later they are latched, the less of that 250 ms
    /// window belongs to the previous action (its last ~50 ms here, against ~125 ms with the
    /// wheels read first). The bumpers and sonar, which choose the action, go together
    /// before them. Seeds 1–20 over the bluetooth model: the wheels first and the sonar
    /// begun ahead learned the thesis policy in 9 (wander-1) and 3 (wander-2) of 20; the
    /// bumpers and sonar first and the wheels second, 16 and 8; this order, 16 and 13-14.
    fn finish_one_at_a_time(
        &mut self,
        lsread: &[u8],
        tally: &mut Tally,
    ) -> Result<(Vec<Vec<u8>>, SonarRead), BrickError> {
        let reads = self.plan.reads.clone();
        let mut datas = vec![Vec::new(); reads.len()];
        let begun = match self.opts.read_sonar {
            true => Some(self.begin_sonar(tally)?),
            false => None,
        };
        let is_input = |r: &plan::IoRead| r.module == plan::Module::Input;
        for (i, r) in reads.iter().enumerate().filter(|(_, r)| is_input(r)) {
            datas[i] = self.read_io_map(r, tally)?;
        }
        let sonar = self.collect_sonar(begun, lsread, tally)?;
        for (i, r) in reads.iter().enumerate().filter(|(_, r)| !is_input(r)) {
            datas[i] = self.read_io_map(r, tally)?;
        }
        let datas = self.fit_plan(datas, tally)?;
        Ok((datas, sonar))
    }

    /// The LSREAD of a sonar transaction begun at `begun`, once its transfer is done (over
    /// Bluetooth the bumpers' round trip outlasts it; over USB this waits).
    fn collect_sonar(
        &mut self,
        begun: Option<Duration>,
        lsread: &[u8],
        tally: &mut Tally,
    ) -> Result<SonarRead, BrickError> {
        let Some(t0) = begun else {
            return Ok(NO_SONAR);
        };
        let ready = t0 + SONAR_TRANSFER + self.link.request_jitter();
        self.clock.sleep_until(ready);
        self.read_sonar(None, lsread, tally)
    }

    fn read_sonar_if_used(
        &mut self,
        first: Option<Vec<u8>>,
        lsread: &[u8],
        tally: &mut Tally,
    ) -> Result<SonarRead, BrickError> {
        match self.opts.read_sonar {
            true => self.read_sonar(first, lsread, tally),
            false => Ok(NO_SONAR),
        }
    }

    /// One READ IO MAP with its reply.
    fn read_io_map(&mut self, r: &plan::IoRead, tally: &mut Tally) -> Result<Vec<u8>, BrickError> {
        let t = wire::read_io_map(r.module, r.offset, r.len)?;
        let reply = self.ask(&t, Some(tally))?;
        wire::decode_io_map(&reply)
    }

    /// The replies, or, where the link clamps READ IO MAP below what the plan assumed (a sim
    /// link with USB timing, say), the reads split to fit and read again, once.
    fn fit_plan(
        &mut self,
        datas: Vec<Vec<u8>>,
        tally: &mut Tally,
    ) -> Result<Vec<Vec<u8>>, BrickError> {
        let Some(n) = self.plan.clamped_to(&datas) else {
            return Ok(datas);
        };
        tracing::info!("the link returns at most {n} bytes per io map read; splitting reads");
        self.plan = self.plan_for(n);
        let reads = self.plan.reads.clone();
        reads.iter().map(|r| self.read_io_map(r, tally)).collect()
    }

    /// The observation plan for this robot on a link returning at most `max_read` bytes.
    fn plan_for(&self, max_read: u16) -> ObservationPlan {
        ObservationPlan::new(
            self.ports.left_wheel.min(2),
            self.ports.right_wheel.min(2),
            self.ports.left_bumper.min(3),
            self.ports.right_bumper.min(3),
            max_read,
        )
    }

    /// Send the plan's READ IO MAPs back to back, with the sonar's LSWRITE and padding ahead
    /// of them and `lsread` behind them when there is one, and return their data and the
    /// LSREAD's reply.
    fn read_io_maps_pipelined(
        &mut self,
        prefix: Vec<Vec<u8>>,
        lsread: Option<&Vec<u8>>,
        tally: &mut Tally,
    ) -> Result<IoMapData, BrickError> {
        let reads: Vec<Vec<u8>> = self
            .plan
            .reads
            .iter()
            .map(|r| wire::read_io_map(r.module, r.offset, r.len))
            .collect::<Result<_, _>>()?;
        let n_reads = reads.len();
        let mut batch = prefix;
        if lsread.is_some() {
            batch.push(self.sonar_lswrite()?);
            let pad = self.sonar_pad.count(n_reads);
            batch.extend(std::iter::repeat_with(|| wire::keep_alive(false)).take(pad));
        }
        let ahead = batch.len();
        batch.extend(reads);
        batch.extend(lsread.cloned());
        let t0 = self.clock.now();
        let replies = self.link.exchange_pipelined(&batch)?;
        let n = batch.len() as u32;
        self.stats.exchanges += n as u64;
        self.stats.round_trips += 1;
        tally.exchanges += n;
        tally.round_trips += 1;
        tally.busy += self.clock.now().saturating_sub(t0);
        // The LSWRITE and the KEEPALIVEs ahead of the reads have no reply.
        let mut replies = replies.into_iter().skip(ahead);
        let mut datas = Vec::with_capacity(n_reads);
        for _ in 0..n_reads {
            let r = replies.next().flatten().ok_or_else(missing_reply)?;
            datas.push(wire::decode_io_map(&r)?);
        }
        let ls = match lsread {
            Some(_) => Some(replies.next().flatten().ok_or_else(missing_reply)?),
            None => None,
        };
        Ok((datas, ls))
    }

    /// Finish the begun sonar transaction: LSREAD straight away, poll while pending, restart
    /// on errors; 255 and `false` once the retries are spent. The third value: the first
    /// LSREAD found the transfer pending.
    fn read_sonar(
        &mut self,
        mut reply: Option<Vec<u8>>,
        lsread: &[u8],
        tally: &mut Tally,
    ) -> Result<(u8, bool, bool), BrickError> {
        let mut polls = 0;
        let mut restarts = 0;
        let mut late = None;
        loop {
            let r = match reply.take() {
                Some(r) => r,
                None => self.ask(lsread, Some(tally))?,
            };
            let outcome = wire::decode_ls_read(&r)?;
            let was_late = *late.get_or_insert(matches!(outcome, wire::Lowspeed::Pending));
            let restart_after = match outcome {
                wire::Lowspeed::Done(bytes) => match bytes.last() {
                    Some(&cm) => return Ok((cm, true, was_late)),
                    None => Duration::ZERO, // idle with nothing: our LSWRITE was not taken
                },
                wire::Lowspeed::Pending => {
                    polls += 1;
                    if polls <= self.opts.sonar_polls {
                        self.wait(Duration::from_millis(1));
                        continue;
                    }
                    Duration::ZERO
                }
                wire::Lowspeed::Failed(status) => {
                    tracing::debug!(%status, "sonar transaction failed, restarting");
                    Duration::from_millis(5)
                }
            };
            restarts += 1;
            if restarts > self.opts.sonar_retries {
                tracing::warn!(
                    "sonar read failed after {} restarts",
                    self.opts.sonar_retries
                );
                return Ok((255, false, was_late));
            }
            self.wait(restart_after);
            polls = 0;
            let t0 = self.begin_sonar(tally)?;
            self.clock.sleep_until(t0 + SONAR_TRANSFER);
        }
    }

    /// The reference path, one sensor at a time as most libraries do it: GETINPUTVALUES per
    /// bumper, GETOUTPUTSTATE per wheel, then LSWRITE, LSGETSTATUS polls and LSREAD, all with
    /// replies. Same values as [`Brick::observe`], many more round trips.
    pub fn observe_one_by_one(&mut self) -> Result<Observation, BrickError> {
        let started = self.clock.now();
        let mut tally = Tally::default();
        let bumper = |brick: &mut Self, port: u8, tally: &mut Tally| -> Result<bool, BrickError> {
            let r = brick.ask(&wire::query(Request::GetInputValues { port })?, Some(tally))?;
            Ok(wire::decode_scaled_value(&r)? != 0)
        };
        let left_bumper = bumper(self, self.ports.left_bumper, &mut tally)?;
        let right_bumper = bumper(self, self.ports.right_bumper, &mut tally)?;
        let wheel = |brick: &mut Self, port: u8, tally: &mut Tally| -> Result<i32, BrickError> {
            let r = brick.ask(&wire::query(Request::GetOutputState { port })?, Some(tally))?;
            wire::decode_tacho_count(&r)
        };
        let left_tacho = wheel(self, self.ports.left_wheel, &mut tally)?;
        let right_tacho = wheel(self, self.ports.right_wheel, &mut tally)?;
        let (sonar_cm, sonar_ok) = self.sonar_with_status(&mut tally)?;
        self.last_tacho = (left_tacho, right_tacho);
        Ok(Observation {
            left_bumper,
            right_bumper,
            sonar_cm,
            sonar_ok,
            left_tacho,
            right_tacho,
            exchanges: tally.exchanges,
            round_trips: tally.round_trips,
            started,
            elapsed: tally.busy,
            sonar_late: false,
        })
    }

    /// nxt-python's sonar sequence: LSWRITE with reply, LSGETSTATUS until a byte is ready
    /// (0x20 swallowed, at most 30 polls), LSREAD; the whole transaction retried on errors.
    fn sonar_with_status(&mut self, tally: &mut Tally) -> Result<(u8, bool), BrickError> {
        let port = self.ports.sonar;
        'attempt: for _ in 0..=self.opts.sonar_retries {
            let t = wire::ls_write(port, &wire::SONAR_READ_DISTANCE, 1, true)?;
            let r = self.ask(&t, Some(tally))?;
            if wire::check_status("sonar lswrite", &t, &r).is_err() {
                self.wait(Duration::from_millis(5));
                continue;
            }
            let mut ready = false;
            for _ in 0..30 {
                let r = self.ask(&wire::query(Request::LsGetStatus { port })?, Some(tally))?;
                match wire::decode_ls_status(&r)? {
                    wire::Lowspeed::Done(n) if n >= 1 => {
                        ready = true;
                        break;
                    }
                    wire::Lowspeed::Done(_) | wire::Lowspeed::Pending => {}
                    wire::Lowspeed::Failed(_) => continue 'attempt,
                }
            }
            if !ready {
                continue;
            }
            let r = self.ask(&wire::query(Request::LsRead { port })?, Some(tally))?;
            if let wire::Lowspeed::Done(bytes) = wire::decode_ls_read(&r)? {
                if let Some(&cm) = bytes.last() {
                    return Ok((cm, true));
                }
            }
        }
        Ok((255, false))
    }
}

/// A sonar read: distance in cm, whether it is valid, whether the first LSREAD found the
/// transfer still running.
type SonarRead = (u8, bool, bool);

/// The sonar read of an observation that does not read the sonar.
const NO_SONAR: SonarRead = (255, false, false);
