//! A horde's checkpoints: what identifies its shape, its state apart from
//! the groups', and saving and loading it through [`crate::checkpoint`].

use super::*;
use crate::checkpoint::Contents;

/// What identifies a horde's shape: a checkpoint loads only into a horde with the same.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
struct Fingerprint {
    features: usize,
    sensors: usize,
    demons: usize,
    /// Per group: learner, demons, constant gamma and lambda.
    groups: Vec<(Learner, usize, Option<f64>, Option<f64>)>,
    /// The checksum of the weights' column order (0: index order).
    columns: u64,
    /// Per user-written or control demon: its id, name and actions.
    custom: Vec<(usize, String, usize)>,
}

/// The horde's state apart from its groups' weights, which follow it in the
/// file group by group, so that no copy of the whole horde is ever held.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub(crate) struct HordeHead {
    fingerprint: Fingerprint,
    steps: u64,
    started: bool,
    awaiting: bool,
    skipped: u64,
    observations: u64,
    x: Vec<u32>,
    observation: Vec<f64>,
    rupee: Vec<Rupee>,
    /// Each user-written or control demon's own state, in the order they were added.
    custom: Vec<Vec<u8>>,
}

/// Custom demons' states from before a load, to put back if a later part of it fails.
pub(crate) struct Undo(Vec<(usize, Vec<u8>)>);

impl Horde {
    fn fingerprint(&self) -> Fingerprint {
        Fingerprint {
            features: self.stream.map.len(),
            sensors: self.stream.map.sensors(),
            demons: self.len(),
            groups: self
                .groups()
                .into_iter()
                .map(|g| (g.learner, g.demons, g.gamma, g.lambda))
                .collect(),
            columns: self.stream.order.as_ref().map_or(0, |order| {
                crate::checkpoint::checksum(bytemuck::cast_slice(order))
            }),
            custom: self
                .custom
                .iter()
                .map(|(id, d)| (*id, d.name().to_string(), d.actions()))
                .collect(),
        }
    }

    /// Saves everything the horde has learned to `path`, atomically: the
    /// weights and traces of every demon (batched, Autostep, control and
    /// user-written), step-size and diagnostic state, RUPEE monitors, the
    /// count of skipped observations and the horde's place in the stream. The
    /// previous file at `path` survives a failed or interrupted write.
    ///
    /// The state is streamed to the file one trace-sharing group at a time,
    /// encoded from where it lies: saving copies no weights.
    ///
    /// A user-written demon that cannot save its state
    /// ([`Demon::save_state`] returns `None`) makes the save fail with an
    /// error naming it, before anything is written.
    pub fn save_checkpoint(&self, path: impl AsRef<std::path::Path>) -> Result<()> {
        let path = path.as_ref();
        let head = self.checkpoint_head(path)?;
        let mut w = crate::checkpoint::Writer::create(path)?;
        w.put(&Contents::Horde)?;
        self.write_checkpoint(&mut w, &head)?;
        w.finish()
    }

    /// Replaces what the horde has learned with a checkpoint made by a horde
    /// of the same shape (features, sensors, groups, demons and their kinds).
    /// A corrupt, truncated, wrong-version or wrong-shape file, or a demon
    /// that refuses its saved state, is refused with an error naming the file
    /// and the horde is left untouched.
    ///
    /// The file is checked whole (checksum) and then decoded twice, one
    /// group at a time: once to check every part fits, once to copy it into
    /// the horde's own buffers, so that loading holds at most one group's
    /// state beside the horde.
    pub fn load_checkpoint(&mut self, path: impl AsRef<std::path::Path>) -> Result<()> {
        let mut r = crate::checkpoint::Reader::open(path)?;
        Contents::Horde.expect(&mut r)?;
        let head = self.check_checkpoint(&mut r)?;
        r.finish()?;
        let undo = self.load_custom(&head, r.path())?;
        let reread = r.rewind().and_then(|()| Contents::Horde.expect(&mut r));
        if let Err(e) = reread {
            self.undo_custom(undo);
            return Err(e);
        }
        self.import_checkpoint(&mut r, head)
    }

    /// The head of a checkpoint of this horde, with every custom demon's state;
    /// refuses (naming the demon) if one cannot save.
    pub(crate) fn checkpoint_head(&self, path: &std::path::Path) -> Result<HordeHead> {
        let mut custom = Vec::with_capacity(self.custom.len());
        for (id, d) in &self.custom {
            let Some(state) = d.save_state() else {
                return Err(Error::Checkpoint {
                    path: path.to_path_buf(),
                    why: format!(
                        "demon {id} ('{}') cannot save its state (its type does not implement \
                         Demon::save_state and Demon::load_state); nothing was written",
                        d.name()
                    ),
                });
            };
            custom.push(state);
        }
        Ok(HordeHead {
            fingerprint: self.fingerprint(),
            steps: self.steps,
            started: self.stream.started,
            awaiting: self.awaiting,
            skipped: self.skipped,
            observations: self.observations,
            x: self.stream.x.clone(),
            observation: self.stream.observation.clone(),
            rupee: self.rupee.clone(),
            custom,
        })
    }

    /// Writes `head`, then each group's state, one group at a time.
    pub(crate) fn write_checkpoint(
        &self,
        w: &mut crate::checkpoint::Writer,
        head: &HordeHead,
    ) -> Result<()> {
        w.put(head)?;
        for g in &self.groups {
            w.put(&g.state())?;
            g.write_weights(w)?;
        }
        Ok(())
    }

    /// Reads a head and every group's state from `r`, checking each fits this
    /// horde; changes nothing. Returns the head.
    pub(crate) fn check_checkpoint(&self, r: &mut crate::checkpoint::Reader) -> Result<HordeHead> {
        let path = r.path().to_path_buf();
        let refuse = |why: String| Error::Checkpoint {
            path: path.clone(),
            why,
        };
        let head: HordeHead = r.take()?;
        let (theirs, mine) = (&head.fingerprint, self.fingerprint());
        if theirs.features != mine.features
            || theirs.sensors != mine.sensors
            || theirs.demons != mine.demons
            || theirs.groups != mine.groups
            || theirs.columns != mine.columns
        {
            return Err(refuse(format!(
                "made by another horde ({} demons in {} groups over {} features; this one has {} in {} over {})",
                theirs.demons,
                theirs.groups.len(),
                theirs.features,
                mine.demons,
                mine.groups.len(),
                mine.features
            )));
        }
        if theirs.custom != mine.custom || head.custom.len() != self.custom.len() {
            let show = |c: &[(usize, String, usize)]| {
                c.iter()
                    .map(|(id, name, _)| format!("{id} '{name}'"))
                    .collect::<Vec<_>>()
                    .join(", ")
            };
            return Err(refuse(format!(
                "made by a horde with other user-written or control demons (it has [{}], this one [{}])",
                show(&theirs.custom),
                show(&mine.custom)
            )));
        }
        let n = self.stream.map.len();
        let sensors = self.stream.map.sensors();
        let monitors_match = head.rupee.len() == self.rupee.len()
            && head.rupee.iter().zip(&self.rupee).all(|(a, b)| b.fits(a));
        let sorted = head.x.windows(2).all(|w| w[0] < w[1]);
        if !monitors_match
            || !sorted
            || head.x.iter().any(|&j| j as usize >= n)
            || (head.started && head.observation.len() != sensors)
            || head.observation.iter().any(|v| !v.is_finite())
        {
            return Err(refuse(
                "state that does not fit this horde's features, sensors or RUPEE monitors".into(),
            ));
        }
        for (k, g) in self.groups.iter().enumerate() {
            let state: state::LoadedGroup = r.take()?;
            if let Some(why) = g.mismatch(&state) {
                return Err(refuse(format!("group {k}: {why}")));
            }
            g.skip_weights(r)?;
        }
        Ok(head)
    }

    /// Loads each custom demon's state from `head`; if one refuses, puts
    /// back those already loaded and returns its error. Returns what to put
    /// back should a later part of the load fail.
    pub(crate) fn load_custom(&mut self, head: &HordeHead, path: &std::path::Path) -> Result<Undo> {
        let mut undo = Undo(Vec::with_capacity(self.custom.len()));
        for (k, state) in head.custom.iter().enumerate() {
            let (id, d) = &mut self.custom[k];
            let failed = match d.save_state() {
                None => Some(format!(
                    "demon {id} ('{}') cannot save its current state, so a failed load could not be undone",
                    d.name()
                )),
                Some(before) => match d.load_state(state) {
                    Ok(()) => {
                        undo.0.push((k, before));
                        None
                    }
                    Err(e) => Some(format!("demon {id}: {e}")),
                },
            };
            if let Some(why) = failed {
                self.undo_custom(undo);
                return Err(Error::Checkpoint {
                    path: path.to_path_buf(),
                    why,
                });
            }
        }
        Ok(undo)
    }

    /// Puts back custom demons' states saved by [`load_custom`](Self::load_custom).
    pub(crate) fn undo_custom(&mut self, undo: Undo) {
        for (k, before) in undo.0 {
            // The demon saved this state itself a moment ago.
            let _ = self.custom[k].1.load_state(&before);
        }
        self.gather();
    }

    /// Reads a head and every group's state again (checked by
    /// [`check_checkpoint`](Self::check_checkpoint)) and copies the groups
    /// into the horde's own buffers, one at a time; then takes the head over.
    pub(crate) fn import_checkpoint(
        &mut self,
        r: &mut crate::checkpoint::Reader,
        head: HordeHead,
    ) -> Result<()> {
        let path = r.path().to_path_buf();
        let changed = |e: Error| Error::Checkpoint {
            path: path.clone(),
            why: format!("changed while it was being loaded ({e}); the horde may be partly loaded"),
        };
        let _: HordeHead = r.take().map_err(changed)?;
        for g in &mut self.groups {
            let state: state::LoadedGroup = r.take().map_err(changed)?;
            if let Some(why) = g.mismatch(&state) {
                return Err(changed(Error::invalid("group", why)));
            }
            g.import(state);
            g.read_weights(r).map_err(changed)?;
        }
        self.rupee = head.rupee;
        self.steps = head.steps;
        self.awaiting = head.awaiting;
        self.skipped = head.skipped;
        self.observations = head.observations;
        self.stream.started = head.started;
        self.stream.x = head.x;
        self.stream.recode_columns();
        self.stream.observation = head.observation;
        self.gather();
        Ok(())
    }
}
