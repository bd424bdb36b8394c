//! The parallel step: the calling thread and the pool's threads take the
//! groups' plans, then the blocks and the user-written demons, one at a
//! time from shared counters.
//!
//! The caller works beside the pool rather than handing it the step and
//! sleeping until it ends: on a small horde (1,000 nexting demons, six
//! blocks of 20 to 30 us on 2 vCPUs) that hand-over and the caller's
//! wake-up cost about what a second thread saved. A thread that starts
//! late finds the work already taken. Each block's step reads only its own
//! state and its group's plan, so which thread takes it changes no bit.

use super::block::{Block, StepInput};
use super::custom::{Demon, Experience};
use super::group::{Group, GroupView};
use super::trace::Signals;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Mutex, OnceLock};

/// One step's work, taken by whichever thread comes first.
struct Work<'a> {
    /// The groups to plan, taken in order.
    groups: Vec<Mutex<Option<&'a mut Group>>>,
    signals: &'a [Signals],
    x: (&'a [u32], &'a [u32]),
    /// Each group's plan once made (after its blocks are in `blocks`),
    /// where its blocks go there, and each block's group.
    views: Vec<OnceLock<GroupView<'a>>>,
    first_block: Vec<usize>,
    group_of: Vec<usize>,
    /// Plans begun and plans ended (or abandoned by a panic).
    next_group: AtomicUsize,
    planned: AtomicUsize,
    /// The blocks, each beside its group, put there by its group's planner.
    blocks: Vec<Mutex<Option<(usize, &'a mut Block)>>>,
    /// The order the blocks are taken in: the costliest first.
    order: Vec<usize>,
    next_block: AtomicUsize,
    custom: Vec<Mutex<Option<&'a mut Box<dyn Demon>>>>,
    next_custom: AtomicUsize,
    /// Threads that have run out of work.
    done: AtomicUsize,
}

/// Counts one more when dropped, also by a panic: no thread waits forever
/// for a plan or a thread that panicked (the panic reaches the caller at
/// the scope's end).
struct Ended<'a>(&'a AtomicUsize);

impl Drop for Ended<'_> {
    fn drop(&mut self) {
        self.0.fetch_add(1, Ordering::Release);
    }
}

/// Spins until `ready`, yielding the core after a while.
fn wait_until(mut ready: impl FnMut() -> bool) {
    let mut spins = 0u32;
    while !ready() {
        spins += 1;
        if spins < 1 << 12 {
            std::hint::spin_loop();
        } else {
            std::thread::yield_now();
        }
    }
}

/// Takes the next item of `items` by `next` with its index, while any is left
/// (`None` inside: another thread's panic left it empty).
fn take<T>(items: &[Mutex<Option<T>>], next: &AtomicUsize) -> Option<(usize, Option<T>)> {
    let i = next.fetch_add(1, Ordering::Relaxed);
    let item = items.get(i)?;
    Some((i, item.lock().unwrap_or_else(|e| e.into_inner()).take()))
}

impl<'a> Work<'a> {
    fn new(
        groups: &'a mut [Group],
        signals: &'a [Signals],
        x: (&'a [u32], &'a [u32]),
        custom: &'a mut [(usize, Box<dyn Demon>)],
    ) -> Self {
        let (mut first_block, mut group_of) = (Vec::with_capacity(groups.len()), Vec::new());
        // (direct, demons, index): a direct group's blocks cost less per demon.
        let mut cost = Vec::new();
        for g in groups.iter() {
            first_block.push(cost.len());
            let direct = g.trace.epochs().is_none();
            for b in &g.blocks {
                group_of.push(first_block.len() - 1);
                cost.push((direct, std::cmp::Reverse(b.len), cost.len()));
            }
        }
        cost.sort_unstable();
        Work {
            views: groups.iter().map(|_| OnceLock::new()).collect(),
            blocks: cost.iter().map(|_| Mutex::new(None)).collect(),
            order: cost.into_iter().map(|(_, _, i)| i).collect(),
            groups: groups.iter_mut().map(|g| Mutex::new(Some(g))).collect(),
            signals,
            x,
            first_block,
            group_of,
            next_group: AtomicUsize::new(0),
            planned: AtomicUsize::new(0),
            next_block: AtomicUsize::new(0),
            custom: custom
                .iter_mut()
                .map(|(_, d)| Mutex::new(Some(d)))
                .collect(),
            next_custom: AtomicUsize::new(0),
            done: AtomicUsize::new(0),
        }
    }

    /// Plans groups while any is left, then steps blocks (each once its
    /// group's plan is made) and user demons while any is left.
    fn drain(&self, input: &StepInput<'_>, experience: &Experience<'_>) {
        let _done = Ended(&self.done);
        let (x, x_next) = self.x;
        while let Some((k, group)) = take(&self.groups, &self.next_group) {
            let _ended = Ended(&self.planned);
            let Some(g) = group else { continue };
            let (view, blocks) = g.plan(x, x_next, input.change, self.signals[k]);
            for (i, b) in blocks.iter_mut().enumerate() {
                let slot = &self.blocks[self.first_block[k] + i];
                *slot.lock().unwrap_or_else(|e| e.into_inner()) = Some((k, b));
            }
            let _ = self.views[k].set(view);
        }
        loop {
            let n = self.next_block.fetch_add(1, Ordering::Relaxed);
            let Some(&i) = self.order.get(n) else { break };
            // Its group's plan may still be in the making on another thread.
            let k = self.group_of[i];
            let all = self.groups.len();
            wait_until(|| {
                self.views[k].get().is_some() || self.planned.load(Ordering::Acquire) == all
            });
            let taken = self.blocks[i]
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .take();
            // A block whose group's plan panicked is left; the panic ends the step.
            if let Some((k, b)) = taken
                && let Some(view) = self.views[k].get()
            {
                b.step(view, input);
            }
        }
        while let Some((_, d)) = take(&self.custom, &self.next_custom) {
            if let Some(d) = d {
                d.update(experience);
            }
        }
    }
}

/// Threads a parallel step takes: the caller and all but one of `pool`'s
/// (rayon's global pool if `None`), as many as the pool has.
pub(crate) fn threads(pool: Option<&rayon::ThreadPool>) -> usize {
    pool.map_or_else(rayon::current_num_threads, |p| p.current_num_threads())
}

/// Wakes the threads of `pool` (rayon's global pool if `None`) a step
/// takes beside the caller, all but one, so that they are awake when the
/// work comes: a job that does nothing each, given as the step begins.
pub(crate) fn wake(pool: Option<&rayon::ThreadPool>) {
    for _ in 1..threads(pool) {
        match pool {
            Some(pool) => pool.spawn(|| {}),
            None => rayon::spawn(|| {}),
        }
    }
}

/// Steps every group (each planned, then its blocks) and every user-written
/// demon on `threads` threads: the caller and `threads - 1` jobs of `pool`
/// (rayon's global pool if `None`).
pub(crate) fn step_parallel(
    pool: Option<&rayon::ThreadPool>,
    groups: &mut [Group],
    signals: &[Signals],
    x: (&[u32], &[u32]),
    custom: &mut [(usize, Box<dyn Demon>)],
    input: &StepInput<'_>,
    experience: &Experience<'_>,
) {
    let work = Work::new(groups, signals, x, custom);
    let threads = threads(pool);
    match pool {
        Some(pool) => pool.in_place_scope(|s| spread(s, threads, &work, input, experience)),
        None => rayon::in_place_scope(|s| spread(s, threads, &work, input, experience)),
    }
}

/// Gives `threads - 1` jobs of `s` the work, and the caller too.
fn spread<'s>(
    s: &rayon::Scope<'s>,
    threads: usize,
    work: &'s Work<'s>,
    input: &'s StepInput<'s>,
    experience: &'s Experience<'s>,
) {
    for _ in 1..threads {
        s.spawn(move |_| work.drain(input, experience));
    }
    work.drain(input, experience);
    // Waiting here keeps the caller awake: the scope's own wait would put
    // it to sleep until the last job's end woke it. A caller that is a
    // pool's thread itself (hordes stepped in a parallel loop) leaves it to
    // the scope, which runs the jobs still queued on it.
    if rayon::current_thread_index().is_none() {
        wait_until(|| work.done.load(Ordering::Acquire) == threads);
    }
}
