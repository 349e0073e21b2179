//! `Detector::stream`: batches through two plan runtimes, so that batch n+1 is uploaded and
//! submitted before batch n is read back and post-processed.

use std::collections::VecDeque;
use web_time::Instant;

use super::{check_images, ms, poisoned, BatchReport, Detector, Frame, Runtime, Timing};
use crate::error::Result;
use crate::plan::{Schedule, Submitted};
use crate::preprocess::FrameSource;

/// A batch whose frames are not all back yet.
struct Assembly {
    index: usize,
    frames: Vec<Option<Result<Frame>>>,
    timing: Timing,
    started: Instant,
    /// Chunks of at most `max_batch` frames still in flight.
    remaining: usize,
}

/// A chunk submitted on runtime `slot`, to be read back.
struct InFlight {
    slot: usize,
    batch: usize,
    /// Input positions of its frames in their batch, and their sizes.
    positions: Vec<usize>,
    dims: Vec<(u32, u32)>,
    schedule: Schedule<'static>,
    submitted: Submitted,
}

impl Detector {
    /// Detect in a sequence of batches, two in flight: while batch n is read back and
    /// post-processed, batch n+1 is already uploaded and running. `on_batch(i, report)` gets
    /// each batch's report in input order (`report.frames` per image, in order, each its
    /// result or its own error; no raw outputs). A batch longer than
    /// [`Detector::max_batch`] runs as several GPU batches. Results equal
    /// [`Detector::run`] on each batch. With the host-decided gate ([`GateMode::Gated`]
    /// without `gpu_gate`) a batch's extras and heads are queued behind the next batch's
    /// backbone, which costs latency; the GPU-driven gate has no such round trip. The first
    /// call allocates a second set of batch buffers, kept for later calls. The outer error
    /// is for failures that cost the whole stream (device lost).
    ///
    /// [`GateMode::Gated`]: crate::GateMode::Gated
    pub fn stream<I, B>(
        &self,
        batches: impl IntoIterator<Item = B>,
        on_batch: impl FnMut(usize, BatchReport),
    ) -> Result<()>
    where
        I: FrameSource,
        B: AsRef<[I]>,
    {
        pollster::block_on(self.stream_async(batches, on_batch))
    }

    /// [`Detector::stream`] as a future.
    // Both runtimes stay locked for the whole stream, across its awaits: calls on one detector
    // run one at a time (runtime first, then the twin, always in that order).
    #[allow(clippy::await_holding_lock)]
    pub async fn stream_async<I, B>(
        &self,
        batches: impl IntoIterator<Item = B>,
        mut on_batch: impl FnMut(usize, BatchReport),
    ) -> Result<()>
    where
        I: FrameSource,
        B: AsRef<[I]>,
    {
        let mut first = self.runtime()?;
        let mut second = self.twin.lock().map_err(|_| poisoned())?;
        if second.is_none() {
            *second = Some(Runtime::new(first.plan.twin(&self.ctx)?));
        }
        let rts: [&mut Runtime; 2] = [&mut first, second.as_mut().expect("just created")];
        let mut waiting: VecDeque<Assembly> = VecDeque::new();
        let mut in_flight: Option<InFlight> = None;
        let mut next_slot = 0;
        for (index, batch) in batches.into_iter().enumerate() {
            let images = batch.as_ref();
            let started = Instant::now();
            let (frames, valid) = check_images(images);
            let chunks = valid.chunks(self.stats.max_batch as usize);
            let timing = Timing { frames: images.len(), ..Default::default() };
            waiting.push_back(Assembly { index, frames, timing, started, remaining: chunks.len() });
            for chunk in chunks {
                let slot = next_slot;
                next_slot = 1 - next_slot;
                let srcs: Vec<&dyn FrameSource> = chunk.iter().map(|&i| &images[i] as &dyn FrameSource).collect();
                let asm = waiting.back_mut().expect("pushed above");
                self.upload(rts[slot], &srcs, &mut asm.timing);
                let schedule = self.schedule(srcs.len() as u32, None, &[]);
                let rt = &mut *rts[slot];
                let submitted = rt.plan.submit(&self.ctx, &schedule, &mut rt.out).await?;
                let dims = srcs.iter().map(|img| img.dimensions()).collect();
                let next = InFlight { slot, batch: index, positions: chunk.to_vec(), dims, schedule, submitted };
                // Only now, with the next chunk queued behind it, wait for the previous one.
                if let Some(prev) = in_flight.replace(next) {
                    self.complete(&mut *rts[prev.slot], prev, &mut waiting).await?;
                }
            }
            deliver(&mut waiting, &mut on_batch);
        }
        if let Some(last) = in_flight.take() {
            self.complete(&mut *rts[last.slot], last, &mut waiting).await?;
        }
        deliver(&mut waiting, &mut on_batch);
        Ok(())
    }

    /// Read back and post-process a chunk into its batch's assembly.
    async fn complete(&self, rt: &mut Runtime, c: InFlight, waiting: &mut VecDeque<Assembly>) -> Result<()> {
        rt.plan.finish(&self.ctx, &c.schedule, c.submitted, &mut rt.out).await?;
        let first = waiting.front().map_or(0, |a| a.index);
        let asm = &mut waiting[c.batch - first];
        let outs = self.collect(rt, &c.dims, false, &mut asm.timing);
        for (&position, (frame, _)) in c.positions.iter().zip(outs) {
            asm.frames[position] = Some(Ok(frame));
        }
        asm.remaining -= 1;
        Ok(())
    }
}

/// Hand over, in order, every batch at the front whose frames are all back.
fn deliver(waiting: &mut VecDeque<Assembly>, on_batch: &mut impl FnMut(usize, BatchReport)) {
    while waiting.front().is_some_and(|a| a.remaining == 0) {
        let Some(mut a) = waiting.pop_front() else { break };
        a.timing.total_ms = ms(a.started);
        let frames = a.frames.into_iter().map(|f| f.expect("every frame is either invalid or processed")).collect();
        on_batch(a.index, BatchReport { frames, raw: Vec::new(), timing: a.timing });
    }
}
