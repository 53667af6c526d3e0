//! The proof that a servo's reply answers this cycle's request.
//!
//! Protocol 2.0 status packets carry no sequence number, so a reply that arrives late (an
//! adapter's latency timer, a slow servo) would pass for the next cycle's. Each servo's
//! Realtime Tick (120), read in the same Sync Read, says when the servo built the reply on its
//! own millisecond clock. At start-up, with every reply paired to its request for certain (one
//! request, a long timeout), the offset between that clock and the host's is measured; in the
//! loop, a reply whose tick is earlier than the request's send time on the servo's clock, by
//! more than a tolerance, answers an earlier request and is refused.
//!
//! With `o = tick − t_send` \[ms\] (the tick modulo 32768, the send time on CLOCK_MONOTONIC), a
//! reply to this cycle's request has `o = C + transit − frac`: the clocks' offset `C`, the time
//! the request took to reach the servo and be handled, and the tick's rounding down to whole
//! milliseconds. A reply to the request `j` cycles earlier was built `j` periods earlier, so its
//! `o` is smaller by about `j · h`. The reference is the start-up's smallest `o` (the pairing is
//! certain there), then follows the fresh replies' `o` at most [`DRIFT_PER_S`] up or down, so
//! that it settles on their typical value and follows a servo clock running faster or slower
//! than the host's, while one slow reply (a late `o`) or one early one moves it by almost
//! nothing. A reply is fresh when `o ≥ reference − tolerance`: its data was sampled no earlier
//! than `tolerance` before this cycle's request was sent. A reply built later than that is
//! accepted even if it answers an earlier request, because its data is as new as this one's.
//! A reply `j` periods old is refused when `j · h` exceeds the tolerance plus the spread of the
//! transit below its typical value: at 200 Hz every stale reply. At 1 kHz a reply one to three
//! cycles old is refused by its length instead (the servo bus rotates its request's length,
//! `devices::servo_bus::rotations`), and an older one by its tick.

/// How fast the reference may move \[ms per s\]: 200 ppm, four times a crystal's usual 50 ppm.
pub const DRIFT_PER_S: f64 = 0.2;

const PERIOD: f64 = 32768.0;

/// `x` wrapped into `(-16384, 16384]` ms.
fn wrap(x: f64) -> f64 {
    let r = x.rem_euclid(PERIOD);
    if r > PERIOD / 2.0 {
        r - PERIOD
    } else {
        r
    }
}

/// What a reply's tick says.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Verdict {
    /// It answers this request.
    Fresh,
    /// It was built `age_ms` before this request reached the servo: an earlier request's.
    Stale {
        /// How much earlier \[ms\].
        age_ms: f64,
    },
    /// Its tick is later than the request's send time by more than [`AHEAD_MS`]: the servo's
    /// clock jumped (a reboot restarts it from 0).
    Jumped {
        /// By how much \[ms\].
        ahead_ms: f64,
    },
}

/// The most a fresh reply's tick may be ahead of the reference \[ms\]: a transit is shorter.
pub const AHEAD_MS: f64 = 10.0;

/// One servo's clock, as the host sees it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TickClock {
    /// The typical `o` of fresh replies \[ms\], relative to the first calibration sample.
    reference: Option<f64>,
    /// The first calibration sample's `o` (keeps the arithmetic away from the wrap).
    base: f64,
    /// The last time `reference` was updated \[ns\].
    at_ns: u64,
    tolerance_ms: f64,
}

impl TickClock {
    /// A clock with no calibration yet, refusing replies older than `tolerance_ms`.
    pub fn new(tolerance_ms: f64) -> TickClock {
        TickClock {
            tolerance_ms,
            ..TickClock::default()
        }
    }

    /// Whether a calibration sample has been taken.
    pub fn is_calibrated(&self) -> bool {
        self.reference.is_some()
    }

    fn observed(&self, tick: u16, sent_ns: u64) -> f64 {
        wrap(f64::from(tick) - sent_ns as f64 * 1e-6 - self.base)
    }

    /// A sample whose pairing with its request is certain (start-up: one request, every reply
    /// waited for): the reference becomes the smallest such `o`.
    pub fn calibrate(&mut self, tick: u16, sent_ns: u64) {
        match self.reference {
            None => {
                self.base = wrap(f64::from(tick) - sent_ns as f64 * 1e-6);
                self.reference = Some(0.0);
            }
            Some(r) => self.reference = Some(r.min(self.observed(tick, sent_ns))),
        }
        self.at_ns = sent_ns;
    }

    /// The verdict on a reply with `tick` to the request sent at `sent_ns`; a fresh reply moves
    /// the reference towards its `o`, at most [`DRIFT_PER_S`]. Uncalibrated: every reply is
    /// fresh (and calibrates).
    pub fn check(&mut self, tick: u16, sent_ns: u64) -> Verdict {
        let Some(r) = self.reference else {
            self.calibrate(tick, sent_ns);
            return Verdict::Fresh;
        };
        let o = self.observed(tick, sent_ns);
        if o > r + AHEAD_MS {
            return Verdict::Jumped { ahead_ms: o - r };
        }
        if o < r - self.tolerance_ms {
            return Verdict::Stale { age_ms: r - o };
        }
        let dt = sent_ns.saturating_sub(self.at_ns) as f64 * 1e-9;
        let step = DRIFT_PER_S * dt;
        self.reference = Some(r + (o - r).clamp(-step, step));
        self.at_ns = sent_ns;
        Verdict::Fresh
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The tick a servo whose clock is `offset_ms` ahead of the host's gives for a request
    /// reaching it at `t_ns`.
    fn tick_at(t_ns: u64, offset_ms: f64) -> u16 {
        ((t_ns as f64 * 1e-6 + offset_ms).floor().rem_euclid(PERIOD)) as u16
    }

    proptest! {
        // Fresh replies (transit up to 1 ms, any clock offset, across the wrap) always pass;
        // replies to a request sent 5 ms or more earlier are always refused.
        #[test]
        fn fresh_passes_and_stale_is_refused(
            offset in 0.0f64..32768.0,
            start_ms in 0u64..100_000,
            transit in proptest::collection::vec(0.0f64..1.0, 50..400),
            stale_at in 10usize..40,
            lag in 1u64..5,
        ) {
            let h_ns = 5_000_000u64;
            let mut c = TickClock::new(2.5);
            let t0 = start_ms * 1_000_000;
            c.calibrate(tick_at(t0 + (transit[0] * 1e6) as u64, offset), t0);
            for (k, tr) in transit.iter().enumerate().skip(1) {
                let sent = t0 + k as u64 * h_ns;
                let fresh = tick_at(sent + (tr * 1e6) as u64, offset);
                prop_assert_eq!(c.check(fresh, sent), Verdict::Fresh, "cycle {}", k);
                if k == stale_at {
                    let old = sent - lag * h_ns;
                    let stale = tick_at(old + (tr * 1e6) as u64, offset);
                    let v = c.check(stale, sent);
                    prop_assert!(matches!(v, Verdict::Stale { .. }), "{:?}", v);
                }
            }
        }

        // Replies handled late now and then (a busy servo, or the twin's Python loop) are
        // fresh, and do not make the next on-time replies look stale.
        #[test]
        fn late_handled_replies_do_not_move_the_reference(
            offset in 0.0f64..32768.0,
            transit in proptest::collection::vec((0.0f64..0.5, 0u8..10, 0.0f64..4.5), 50..600),
        ) {
            let h_ns = 5_000_000u64;
            let mut c = TickClock::new(2.5);
            c.calibrate(tick_at(0, offset), 0);
            for (k, &(tr, pick, late)) in transit.iter().enumerate().skip(1) {
                let sent = k as u64 * h_ns;
                let t = tr + if pick == 0 { late } else { 0.0 };
                let tick = tick_at(sent + (t * 1e6) as u64, offset);
                prop_assert_eq!(c.check(tick, sent), Verdict::Fresh, "cycle {}", k);
            }
        }

        // A servo clock 100 ppm slower or faster than the host's is followed for an hour.
        #[test]
        fn drift_is_followed(ppm in -100.0f64..100.0) {
            let h_ns = 5_000_000u64;
            let mut c = TickClock::new(2.5);
            c.calibrate(0, 0);
            for k in 1..720_000u64 {
                let sent = k * h_ns;
                let servo_ms = sent as f64 * 1e-6 * (1.0 + ppm * 1e-6) + 0.3;
                let tick = (servo_ms.floor().rem_euclid(PERIOD)) as u16;
                prop_assert_eq!(c.check(tick, sent), Verdict::Fresh, "cycle {}", k);
            }
        }
    }

    #[test]
    fn a_stopped_or_restarted_tick_is_stale() {
        let mut c = TickClock::new(2.5);
        c.calibrate(1000, 0);
        assert_eq!(c.check(1005, 5_000_000), Verdict::Fresh);
        // the tick stops
        assert!(matches!(c.check(1005, 10_000_000), Verdict::Stale { age_ms } if age_ms > 4.0));
        // the servo restarted: its tick from 0, behind or (across the wrap) ahead
        assert!(matches!(c.check(3, 15_000_000), Verdict::Stale { .. }));
        let mut c = TickClock::new(2.5);
        c.calibrate(20_000, 0);
        assert!(matches!(c.check(0, 5_000_000), Verdict::Jumped { .. }));
    }
}
