//! The concurrent schedule: an acting loop at a fixed control period on the
//! caller's thread, and the horde learning on a thread of its own.
//!
//! The actor observes, chooses, acts and runs the cheap control update once
//! per period, then hands the observation to the horde through a bounded
//! queue and never waits for it. Overflow policy: the horde skips to the
//! newest observation. When it comes back for work it takes the newest one
//! queued (up to the next episode start) and counts the ones in between as
//! skipped, so its next step runs from its last observation to the newest:
//! its time step stretches and it lags by about one of its own steps. If the
//! queue is full when the actor hands over, the newest queued observation is
//! replaced, so memory stays bounded either way. Learned + skipped =
//! observations handed over; episode starts and ends are never skipped.
//!
//! The two threads share nothing but the queue: during an episode the horde
//! belongs to its thread (the borrow checker enforces it), so there is no
//! data race; its predictions are the agent's again when the episode ends.

use std::collections::VecDeque;
use std::sync::{Condvar, Mutex};
use std::time::{Duration, Instant};

use super::{Agent, CycleRecord, Cycles, HordeLag, ns};
use crate::clock::Time;
use crate::control::Transition;
use crate::env::{AsyncEnv, Observation};
use crate::error::{Error, Result};
use crate::horde::Horde;
use crate::stats::median;

/// What the actor hands the horde.
struct Message {
    sensors: Vec<f64>,
    observed: Time,
    start: bool,
    terminal: bool,
}

#[derive(Default)]
struct Queue {
    items: VecDeque<Message>,
    closed: bool,
    skipped: u64,
}

/// A bounded queue that coalesces on overflow.
struct Mailbox {
    queue: Mutex<Queue>,
    ready: Condvar,
    capacity: usize,
}

impl Mailbox {
    fn new(capacity: usize) -> Self {
        Mailbox {
            queue: Mutex::new(Queue::default()),
            ready: Condvar::new(),
            capacity,
        }
    }

    fn push(&self, m: Message) {
        let mut q = self
            .queue
            .lock()
            .expect("the horde thread never panics holding the lock");
        let full = q.items.len() >= self.capacity;
        match q.items.back_mut() {
            Some(last) if full && !last.start && !m.start && !last.terminal => {
                *last = m;
                q.skipped += 1;
            }
            _ => q.items.push_back(m),
        }
        drop(q);
        self.ready.notify_one();
    }

    fn close(&self) {
        self.queue.lock().expect("lock").closed = true;
        self.ready.notify_one();
    }

    /// The next message (the newest of a run of steps), or None once closed and drained.
    fn pop(&self) -> Option<Message> {
        let mut q = self.queue.lock().expect("lock");
        loop {
            if let Some(mut m) = q.items.pop_front() {
                while !m.start && !m.terminal && q.items.front().is_some_and(|n| !n.start) {
                    m = q.items.pop_front().expect("a front item");
                    q.skipped += 1;
                }
                return Some(m);
            }
            if q.closed {
                return None;
            }
            q = self.ready.wait(q).expect("lock");
        }
    }

    fn skipped(&self) -> u64 {
        self.queue.lock().expect("lock").skipped
    }
}

/// The horde's side: learn from every message until the actor closes the
/// queue. Returns the transitions learned, each one's lag, and the times of
/// the steps before the terminal one.
fn learn(
    horde: &mut Horde,
    mailbox: &Mailbox,
    now: impl Fn() -> Time,
) -> Result<(u64, Vec<f64>, Vec<f64>)> {
    let (mut learned, mut lags, mut steps) = (0, Vec::new(), Vec::new());
    let mut failure = None;
    while let Some(m) = mailbox.pop() {
        if failure.is_some() {
            continue;
        }
        let t = Instant::now();
        let r = if m.start {
            horde.start(&m.sensors)
        } else {
            horde.step(&m.sensors, m.terminal)
        };
        match r {
            Ok(()) if !m.start => {
                learned += 1;
                // The terminal step runs after the episode has ended, as in
                // the sequential schedules, whose step medians leave it out too.
                if !m.terminal {
                    steps.push(t.elapsed().as_secs_f64() * 1e6);
                }
                lags.push(now().micros_since(m.observed));
            }
            Ok(()) => {}
            Err(e) => failure = Some(e),
        }
    }
    match failure {
        Some(e) => Err(e),
        None => Ok((learned, lags, steps)),
    }
}

/// Waits until `env.now()` reaches `t`: sleeps while far, then yields.
fn wait_until(env: &dyn AsyncEnv, t: Time) {
    loop {
        let left = t.micros_since(env.now());
        if left <= 0.0 {
            return;
        }
        if left > 300.0 {
            std::thread::sleep(Duration::from_micros((left - 200.0) as u64));
        } else {
            std::thread::yield_now();
        }
    }
}

/// Runs one episode in the concurrent schedule.
pub(super) fn run(
    agent: &mut Agent,
    env: &mut dyn AsyncEnv,
    cycles: &mut Cycles,
) -> Result<HordeLag> {
    let mut obs = Observation::default();
    let mut c = agent.begin(env, &mut obs)?;
    let period = agent.params.control_period;
    let limit = agent.params.episode_limit;
    let mailbox = Mailbox::new(agent.params.queue);
    let Agent {
        controller,
        control_features,
        horde,
        ..
    } = agent;
    let start = obs.time;
    mailbox.push(Message {
        sensors: obs.sensors.clone(),
        observed: obs.time,
        start: true,
        terminal: false,
    });
    let (acted, learned) = std::thread::scope(|scope| {
        let clock_env = EnvClock::of(env);
        let mailbox = &mailbox;
        let worker = scope.spawn(move || learn(horde, mailbox, move || clock_env.now()));
        let mut next = obs.time.add_secs(period);
        let acted: Result<()> = (|| loop {
            wait_until(env, next);
            env.observe_into(&mut obs)?;
            next = next.add_secs(period);
            if next < obs.time {
                next = obs.time.add_secs(period);
            }
            if obs.done() {
                controller.learn(&Transition::terminal(&c.x, c.a, obs.reward))?;
                mailbox.push(Message {
                    sensors: obs.sensors.clone(),
                    observed: obs.time,
                    start: false,
                    terminal: obs.terminated,
                });
                return Ok(());
            }
            if obs.time.secs_since(start) > limit {
                return Err(Error::Order(
                    "the episode ran past the agent's episode_limit",
                ));
            }
            let t0 = Instant::now();
            control_features.active(&obs.sensors, &mut c.x_next);
            let a_next = controller.choose(&c.x_next)?;
            let choose_ns = ns(t0);
            let chosen = env.now();
            let acted = env.act(a_next)?;
            let t_learn = Instant::now();
            controller.learn(&Transition::new(&c.x, c.a, obs.reward, &c.x_next, a_next))?;
            let control_ns = ns(t_learn);
            mailbox.push(Message {
                sensors: obs.sensors.clone(),
                observed: obs.time,
                start: false,
                terminal: false,
            });
            cycles.push(CycleRecord {
                observed: obs.time,
                chosen,
                acted: Some(acted),
                horde_start: acted,
                horde_end: acted,
                action: a_next,
                choose_ns,
                control_ns,
                features_ns: 0,
                learn_ns: control_ns,
                interrupted: false,
            });
            std::mem::swap(&mut c.x, &mut c.x_next);
            c.a = a_next;
        })();
        mailbox.close();
        let learned = worker
            .join()
            .map_err(|_| Error::Order("the horde thread panicked"));
        (acted, learned)
    });
    acted?;
    let (learned, lags, steps) = learned??;
    Ok(HordeLag {
        learned,
        skipped: mailbox.skipped(),
        lag_us_median: median(lags),
        step_us_median: median(steps),
    })
}

/// The environment's clock, readable from the horde's thread while the actor holds the environment.
#[derive(Clone, Copy)]
struct EnvClock {
    origin: Instant,
    at_origin: Time,
}

impl EnvClock {
    fn of(env: &dyn AsyncEnv) -> Self {
        EnvClock {
            origin: Instant::now(),
            at_origin: env.now(),
        }
    }

    fn now(&self) -> Time {
        self.at_origin + self.origin.elapsed()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::preset::Preset;

    fn message(start: bool, terminal: bool, sensors: usize) -> Message {
        Message {
            sensors: vec![0.5; sensors],
            observed: Time::ZERO,
            start,
            terminal,
        }
    }

    #[test]
    fn the_horde_thread_times_every_step_but_the_terminal_one() {
        let preset = Preset::built_in("arm").expect("the arm preset");
        let mut builder = Horde::builder(preset.tile_coder()).threads(1);
        for spec in preset.demons(4) {
            builder.add(spec).expect("an arm demon");
        }
        let mut horde = builder.build().expect("a small load");
        let sensors = preset.sensors.len();
        let mailbox = Mailbox::new(8);
        let (learned, lags, steps) = std::thread::scope(|scope| {
            let worker = scope.spawn(|| learn(&mut horde, &mailbox, || Time::ZERO));
            let phases = [(true, false), (false, false), (false, false), (false, true)];
            for (start, terminal) in phases {
                // One message queued at a time, so that none is coalesced.
                while !mailbox.queue.lock().expect("lock").items.is_empty() {
                    std::thread::yield_now();
                }
                mailbox.push(message(start, terminal, sensors));
            }
            mailbox.close();
            worker.join().expect("the horde thread").expect("learns")
        });
        assert_eq!(
            learned, 3,
            "the start learns nothing; the two steps and the terminal one do"
        );
        assert_eq!(lags.len(), 3);
        assert_eq!(
            steps.len(),
            2,
            "the terminal step is left out of the step times"
        );
    }
}
