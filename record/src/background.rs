//! An [`EpisodeRecorder`] on a thread of its own, for parallel evaluation: workers hand finished
//! episodes over through a bounded queue and go on with the next one, instead of taking turns
//! at one lock while a view's 0.4 MB goes through the MCAP writer.

use std::sync::mpsc::{sync_channel, SyncSender};
use std::thread::JoinHandle;

use roep_agent::Trace;

use crate::{EpisodeInfo, EpisodeRecorder, InOrder, RecordError};

/// Episodes the queue holds before a worker waits: enough to absorb a burst of workers
/// finishing together, few enough that memory stays bounded (each holds its views).
const QUEUE: usize = 16;

enum Job {
    /// Episode `index` of the current set, written in index order ([`InOrder`]).
    InSet(u64, Box<(Trace, EpisodeInfo)>),
    /// A new set starts: whatever of the last one waits is written first.
    NewSet,
    /// An episode outside any set (a scenario), written at once after what waits.
    Now(Box<(Trace, EpisodeInfo)>),
}

/// What the writer thread hands back: the recorder, and the first error (after which nothing
/// more was written).
type Outcome = (EpisodeRecorder, Option<RecordError>);

/// Writes episodes to an [`EpisodeRecorder`] on its own thread; [`BackgroundRecorder::finish`]
/// returns the recorder once everything handed over is written.
pub struct BackgroundRecorder {
    queue: Option<SyncSender<Job>>,
    writer: Option<JoinHandle<Outcome>>,
    window: usize,
}

impl BackgroundRecorder {
    /// Starts the writer thread; within a set, at most `window` finished episodes wait for an
    /// earlier one (see [`InOrder`]).
    pub fn start(mut recorder: EpisodeRecorder, window: usize) -> std::io::Result<Self> {
        let window = window.max(1);
        let (queue, jobs) = sync_channel::<Job>(QUEUE);
        let writer = std::thread::Builder::new().name("roep-record".into()).spawn(move || {
            let mut order = InOrder::new(0, window);
            let mut error = None;
            let mut write = |items: Vec<(Trace, EpisodeInfo)>, error: &mut Option<RecordError>| {
                for (trace, info) in items {
                    if error.is_none() {
                        if let Err(e) = recorder.add(&trace, &info) {
                            *error = Some(e);
                        }
                    }
                }
            };
            for job in jobs {
                match job {
                    Job::InSet(index, item) => write(order.push(index, *item), &mut error),
                    Job::NewSet => write(order.drain(), &mut error),
                    Job::Now(item) => {
                        write(order.drain(), &mut error);
                        write(vec![*item], &mut error);
                    }
                }
            }
            write(order.drain(), &mut error);
            (recorder, error)
        })?;
        Ok(BackgroundRecorder { queue: Some(queue), writer: Some(writer), window })
    }

    /// How many finished episodes of a set may wait for an earlier one. An evaluation that
    /// starts no episode this far ahead of its oldest unfinished one (`LevelControl::ahead`)
    /// has every set written strictly in order.
    pub fn window(&self) -> usize {
        self.window
    }

    /// Hands over episode `index` of the current set; waits only while the queue is full.
    pub fn push(&self, index: u64, trace: Trace, info: EpisodeInfo) {
        self.send(Job::InSet(index, Box::new((trace, info))));
    }

    /// Starts a new set of episodes (indices from 0 again).
    pub fn new_set(&self) {
        self.send(Job::NewSet);
    }

    /// Hands over an episode that belongs to no set.
    pub fn now(&self, trace: Trace, info: EpisodeInfo) {
        self.send(Job::Now(Box::new((trace, info))));
    }

    fn send(&self, job: Job) {
        // The writer only stops when the queue closes, or by panicking, which `finish` reports.
        if let Some(q) = &self.queue {
            let _ = q.send(job);
        }
    }

    /// Waits until everything handed over is written and returns the recorder, or the first
    /// error a write met.
    pub fn finish(mut self) -> Result<EpisodeRecorder, RecordError> {
        self.queue = None;
        let writer = self.writer.take().expect("joined only here");
        match writer.join() {
            Ok((recorder, None)) => Ok(recorder),
            Ok((_, Some(e))) => Err(e),
            Err(_) => Err(RecordError::Encode { topic: "(all)".into(), reason: "the recording thread panicked".into() }),
        }
    }
}

impl Drop for BackgroundRecorder {
    fn drop(&mut self) {
        self.queue = None;
        if let Some(w) = self.writer.take() {
            let _ = w.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::episode::tests::episode;
    use crate::Recorder;
    use roep_sim::Catalog;

    #[test]
    fn episodes_handed_over_out_of_order_are_written_in_order_and_all_of_them() {
        let c = Catalog::embedded();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.mcap");
        let rec = EpisodeRecorder::new(Recorder::create(&path).unwrap());
        let bg = BackgroundRecorder::start(rec, 4).unwrap();
        let info = |label: &str| EpisodeInfo { label: label.into(), truth: Some(roep_agent::Answer::YES), scene: None };
        for i in [1u64, 0, 3, 2] {
            bg.push(i, episode(c, i), info("L1"));
        }
        bg.new_set();
        bg.push(0, episode(c, 10), info("L2"));
        bg.now(episode(c, 20), info("scenario"));
        let rec = bg.finish().unwrap();
        assert_eq!(rec.episodes(), 6);
        rec.finish().unwrap();
        let seeds: Vec<u64> = crate::read_traces(&path).unwrap().traces.iter().map(|(_, t)| t.seed).collect();
        assert_eq!(seeds, vec![0, 1, 2, 3, 10, 20]);
    }
}
