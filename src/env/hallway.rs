//! HallwayWorld, the paper's Section 2: turn into the opening as soon as it appears.
//!
//! A vertical hallway `x in [0, width]`, `y in [0, length]`, walled left,
//! right and at the top. The left wall has an opening `[lo, lo + opening_size)`
//! (its bottom edge `lo` drawn uniformly from `[opening_min, opening_max]` at
//! each reset) into a side corridor `x in [-corridor, 0]` whose far end
//! (`x = -corridor`) is the terminal square. The agent is a point starting at
//! rest at `(width / 2, y0)`, `y0` drawn from `[start_min, start_max]`.
//!
//! Two actions, [`UP`] and [`LEFT`], set the direction of motion at `speed`;
//! the agent keeps moving until the other action arrives, it hits a wall
//! (reward -1, it stops there; pushing into a wall it rests against is
//! another hit), or it reaches the terminal square ([`EndReason::Terminal`]).
//! Time costs `duration_cost` per second as it passes, handed out by each
//! observation for the time since the one before, so an episode's rewards
//! add up to `-duration_cost * (t_end - t_0) - hits` however often the agent
//! observes and acts. If `time_limit` seconds pass first, the episode ends
//! there ([`EndReason::TimeLimit`]): an agent that overshoots the opening can
//! never come back down, and pays for the whole limit.
//!
//! The position is a closed-form function of the clock between events (hits,
//! turns), and the event instants are computed exactly, so the state does not
//! depend on how often it is read.
//!
//! Sensors, in order ([`HALLWAY_SENSORS`]):
//! 0. wall on the left, 0 or 1 (the paper's only observation; 0 in the
//!    opening and in the side corridor);
//! 1. x, m;
//! 2. y, m.
//!
//! The control state is [`WALL`] or [`OPENING`]. The onset is the instant
//! the agent, moving up the hallway, reaches the opening's bottom edge; the
//! response action is [`LEFT`].
//!
//! With the defaults the opening takes 100 ms to pass at full speed, so an
//! agent whose reaction exceeds about 100 ms overshoots it.

use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};

use super::{
    AsyncEnv, DEFAULT_RECORD_LIMIT, EndReason, EpisodeLog, NOT_STARTED, Observation, check_action,
    check_finite,
};
use crate::clock::{Clock, Time, TimeSource};
use crate::error::{Error, Result, check_positive};

/// HallwayWorld's action "move up".
pub const UP: usize = 0;
/// HallwayWorld's action "move left".
pub const LEFT: usize = 1;
/// HallwayWorld's control state when a wall is on the agent's left.
pub const WALL: u32 = 0;
/// HallwayWorld's control state when no wall is on the agent's left (the opening, the side corridor).
pub const OPENING: u32 = 1;
/// Names of HallwayWorld's sensors, in order.
pub const HALLWAY_SENSORS: [&str; 3] = ["wall_left", "x", "y"];

/// Parameters of [`HallwayWorld`]; lengths in metres, times in seconds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HallwayParams {
    /// Width of the hallway (default 0.2).
    pub width: f64,
    /// Length of the hallway, bottom to the top wall (default 1.0).
    pub length: f64,
    /// Lowest starting height (default 0.0).
    pub start_min: f64,
    /// Highest starting height (default 0.1).
    pub start_max: f64,
    /// Lowest bottom edge of the opening (default 0.3).
    pub opening_min: f64,
    /// Highest bottom edge of the opening (default 0.6).
    pub opening_max: f64,
    /// Height of the opening (default 0.1).
    pub opening_size: f64,
    /// Length of the side corridor to the terminal square (default 0.2).
    pub corridor: f64,
    /// Speed, m/s (default 1.0).
    pub speed: f64,
    /// Terminal reward per second of the episode, charged negatively (default 1.0).
    pub duration_cost: f64,
    /// Longest episode, seconds (default 3.0).
    pub time_limit: f64,
    /// Seed of the starting heights and the openings.
    pub seed: u64,
    /// Most observation and action records kept per episode.
    pub record_limit: usize,
}

impl Default for HallwayParams {
    fn default() -> Self {
        HallwayParams {
            width: 0.2,
            length: 1.0,
            start_min: 0.0,
            start_max: 0.1,
            opening_min: 0.3,
            opening_max: 0.6,
            opening_size: 0.1,
            corridor: 0.2,
            speed: 1.0,
            duration_cost: 1.0,
            time_limit: 3.0,
            seed: 0,
            record_limit: DEFAULT_RECORD_LIMIT,
        }
    }
}

impl HallwayParams {
    /// Checks every parameter.
    pub fn validate(&self) -> Result<()> {
        check_positive("width", self.width)?;
        check_positive("length", self.length)?;
        check_positive("opening_size", self.opening_size)?;
        check_positive("corridor", self.corridor)?;
        check_positive("speed", self.speed)?;
        check_positive("time_limit", self.time_limit)?;
        check_finite("duration_cost", self.duration_cost)?;
        super::check_window("start heights", self.start_min, self.start_max)?;
        super::check_window("opening heights", self.opening_min, self.opening_max)?;
        if self.start_max >= self.opening_min {
            return Err(Error::invalid(
                "start_max",
                format!(
                    "{} m is not below the lowest opening at {} m",
                    self.start_max, self.opening_min
                ),
            ));
        }
        if self.opening_max + self.opening_size >= self.length {
            return Err(Error::invalid(
                "opening_max",
                format!(
                    "the opening would reach {} m, not below the top wall at {} m",
                    self.opening_max + self.opening_size,
                    self.length
                ),
            ));
        }
        if self.record_limit == 0 {
            return Err(Error::invalid("record_limit", "must be at least 1"));
        }
        Ok(())
    }
}

/// What one episode of [`HallwayWorld`] was dealt at its reset.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct HallwayLayout {
    /// Starting x (the hallway's middle).
    pub start_x: f64,
    /// Starting y.
    pub start_y: f64,
    /// Bottom edge of the opening.
    pub opening_lo: f64,
    /// Top edge of the opening (exclusive).
    pub opening_hi: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Dir {
    Up,
    Left,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Event {
    Hit,
    Terminal,
}

#[derive(Clone, Debug)]
struct Episode {
    limit: Time,
    layout: HallwayLayout,
    /// Instant of the last event (start, turn, hit); the position below is at it.
    t: Time,
    x: f64,
    y: f64,
    dir: Option<Dir>,
    /// Rewards not yet handed out.
    pending: f64,
    /// The instant up to which the time cost has been handed out.
    charged: Time,
}

impl Episode {
    fn in_opening(&self, y: f64) -> bool {
        self.layout.opening_lo <= y && y < self.layout.opening_hi
    }

    fn wall_left(&self, x: f64, y: f64) -> bool {
        x >= 0.0 && !self.in_opening(y)
    }

    /// The position at `now`, assuming no event between `t` and `now`.
    fn position(&self, now: Time, p: &HallwayParams) -> (f64, f64) {
        let d = p.speed * now.secs_since(self.t).max(0.0);
        match self.dir {
            None => (self.x, self.y),
            Some(Dir::Up) => {
                let ceiling = if self.x < 0.0 {
                    self.layout.opening_hi
                } else {
                    p.length
                };
                (self.x, (self.y + d).min(ceiling))
            }
            Some(Dir::Left) => (
                if self.x < 0.0 || self.in_opening(self.y) {
                    (self.x - d).max(-p.corridor)
                } else {
                    (self.x - d).max(0.0)
                },
                self.y,
            ),
        }
    }

    /// Seconds after `t` of the next hit or arrival, and which.
    fn next_event(&self, p: &HallwayParams) -> Option<(f64, Event)> {
        match self.dir? {
            Dir::Up => {
                let ceiling = if self.x < 0.0 {
                    self.layout.opening_hi
                } else {
                    p.length
                };
                Some(((ceiling - self.y).max(0.0) / p.speed, Event::Hit))
            }
            Dir::Left if self.x < 0.0 || self.in_opening(self.y) => {
                Some(((self.x + p.corridor).max(0.0) / p.speed, Event::Terminal))
            }
            Dir::Left => Some((self.x.max(0.0) / p.speed, Event::Hit)),
        }
    }
}

/// The paper's Hallway World on a clock: see the [module docs](self).
#[derive(Debug)]
pub struct HallwayWorld<C: TimeSource = Clock> {
    params: HallwayParams,
    clock: C,
    rng: Xoshiro256PlusPlus,
    episodes: u64,
    episode: Option<Episode>,
    log: EpisodeLog,
}

impl<C: TimeSource> HallwayWorld<C> {
    /// The task with the given parameters, reading `clock`. No episode runs until [`reset`](AsyncEnv::reset).
    pub fn new(params: HallwayParams, clock: C) -> Result<Self> {
        params.validate()?;
        Ok(HallwayWorld {
            rng: Xoshiro256PlusPlus::seed_from_u64(params.seed),
            params,
            clock,
            episodes: 0,
            episode: None,
            log: EpisodeLog::default(),
        })
    }

    /// The parameters.
    pub fn params(&self) -> &HallwayParams {
        &self.params
    }

    /// The current episode's start and opening: for tests and oracles; an agent must not read it.
    pub fn layout(&self) -> Option<HallwayLayout> {
        self.episode.as_ref().map(|e| e.layout)
    }

    /// Applies every event up to `now`: the onset, hits, arrival, the time limit.
    fn advance(&mut self, now: Time) {
        let p = &self.params;
        let Some(ep) = self.episode.as_mut() else {
            return;
        };
        while !self.log.ended() {
            // The onset: moving up the hallway across the opening's bottom edge.
            if ep.dir == Some(Dir::Up) && ep.x >= 0.0 && ep.y < ep.layout.opening_lo {
                let cross = ep.t.add_secs((ep.layout.opening_lo - ep.y) / p.speed);
                if cross <= now && cross <= ep.limit {
                    self.log.note_onset(cross);
                }
            }
            let event = ep.next_event(p).map(|(s, e)| (ep.t.add_secs(s), e));
            if ep.limit <= now && event.is_none_or(|(t, _)| ep.limit < t) {
                (ep.x, ep.y) = ep.position(ep.limit, p);
                ep.t = ep.limit;
                ep.dir = None;
                self.log.finish(ep.limit, EndReason::TimeLimit);
                break;
            }
            let Some((t, kind)) = event.filter(|&(t, _)| t <= now) else {
                break;
            };
            match (kind, ep.dir) {
                (Event::Hit, Some(Dir::Up)) => {
                    ep.y = if ep.x < 0.0 {
                        ep.layout.opening_hi
                    } else {
                        p.length
                    };
                    ep.pending -= 1.0;
                }
                (Event::Hit, _) => {
                    ep.x = 0.0;
                    ep.pending -= 1.0;
                }
                (Event::Terminal, _) => {
                    ep.x = -p.corridor;
                    self.log.finish(t, EndReason::Terminal);
                }
            }
            ep.t = t;
            ep.dir = None;
        }
    }
}

impl<C: TimeSource> AsyncEnv for HallwayWorld<C> {
    fn actions(&self) -> usize {
        2
    }

    fn sensors(&self) -> usize {
        HALLWAY_SENSORS.len()
    }

    fn now(&self) -> Time {
        self.clock.now()
    }

    fn reset(&mut self) -> Result<()> {
        let now = self.clock.now();
        if self.episode.is_some() {
            self.advance(now);
            self.log.finish(now, EndReason::Abandoned);
        }
        let p = &self.params;
        let start_y = p.start_min + (p.start_max - p.start_min) * self.rng.random::<f64>();
        let lo = p.opening_min + (p.opening_max - p.opening_min) * self.rng.random::<f64>();
        let layout = HallwayLayout {
            start_x: p.width / 2.0,
            start_y,
            opening_lo: lo,
            opening_hi: lo + p.opening_size,
        };
        self.episode = Some(Episode {
            limit: now.add_secs(p.time_limit),
            layout,
            t: now,
            x: layout.start_x,
            y: layout.start_y,
            dir: None,
            pending: 0.0,
            charged: now,
        });
        self.log = EpisodeLog::begin(self.episodes, now, LEFT, None, p.record_limit);
        self.episodes += 1;
        Ok(())
    }

    fn observe_into(&mut self, out: &mut Observation) -> Result<()> {
        let now = self.clock.now();
        self.advance(now);
        let p = &self.params;
        let ep = self.episode.as_mut().ok_or(Error::Order(NOT_STARTED))?;
        let at = if self.log.ended() { ep.t } else { now };
        let (x, y) = ep.position(at, p);
        let wall = ep.wall_left(x, y);
        // Time costs as it passes, handed out by each observation for the time
        // since the last: the episode's rewards add up to minus
        // `duration_cost` per second of it, however often it is observed.
        let until = self.log.end.map_or(now, |e| e.time.min(now));
        let cost = p.duration_cost * until.secs_since(ep.charged).max(0.0);
        ep.charged = ep.charged.max(until);
        let reward = ep.pending - cost;
        ep.pending = 0.0;
        out.sensors.clear();
        out.sensors.extend([f64::from(u8::from(wall)), x, y]);
        let ended = self.log.ended();
        self.log
            .hand_out(out, now, reward, ended, if wall { WALL } else { OPENING });
        Ok(())
    }

    fn act(&mut self, action: usize) -> Result<Time> {
        check_action(action, 2)?;
        let now = self.clock.now();
        self.advance(now);
        let p = &self.params;
        let ep = self.episode.as_mut().ok_or(Error::Order(NOT_STARTED))?;
        let running = !self.log.ended();
        self.log.record_action(now, action, running);
        let dir = if action == UP { Dir::Up } else { Dir::Left };
        if running && ep.dir != Some(dir) {
            (ep.x, ep.y) = ep.position(now, p);
            ep.t = now;
            ep.dir = Some(dir);
            // A push into a wall the agent rests against is a hit at once.
            self.advance(now);
        }
        Ok(now)
    }

    fn log(&self) -> &EpisodeLog {
        &self.log
    }
}
