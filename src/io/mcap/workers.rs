//! Chunk decompression, inline or on worker threads: zstd and LZ4
//! decoders reused from chunk to chunk, CRC checks, and the pool that keeps
//! chunks in flight while the calling thread walks them in file order.

use std::{
    collections::VecDeque,
    io::Read,
    path::{Path, PathBuf},
    sync::{
        Arc, Condvar, Mutex, MutexGuard,
        mpsc::{self, Receiver},
    },
    thread::JoinHandle,
};

use super::RecordError;
use super::items::{Item, SkipReason};
use super::walk::{ChunkCodec, Predecoded, RawChunk, WalkCtx, prewalk};

/// Per-thread decompression state, reused from chunk to chunk.
#[derive(Default)]
pub(super) struct Decoders {
    pub(super) zstd: Option<zstd::bulk::Decompressor<'static>>,
}

impl Decoders {
    /// Decompresses (unless `ChunkCodec::None`) and checks the CRC. Returns whether
    /// the records are in `out` (true) or still in `input` (uncompressed chunk).
    pub(super) fn unpack(
        &mut self,
        codec: ChunkCodec,
        input: &[u8],
        declared: usize,
        crc: u32,
        out: &mut Vec<u8>,
    ) -> Result<bool, SkipReason> {
        let in_out = match codec {
            ChunkCodec::None => {
                if input.len() != declared {
                    return Err(SkipReason::SizeMismatch {
                        declared: declared as u64,
                        actual: input.len() as u64,
                    });
                }
                false
            }
            ChunkCodec::Zstd => {
                let z = match &mut self.zstd {
                    Some(z) => z,
                    None => self.zstd.insert(
                        zstd::bulk::Decompressor::new()
                            .map_err(|e| SkipReason::Decompress(e.to_string()))?,
                    ),
                };
                out.clear();
                out.reserve(declared);
                z.decompress_to_buffer(input, out)
                    .map_err(|e| SkipReason::Decompress(format!("zstd: {e}")))?;
                true
            }
            ChunkCodec::Lz4 => {
                lz4_decompress(input, declared, out)?;
                true
            }
        };
        let data: &[u8] = if in_out { out } else { input };
        if data.len() != declared {
            return Err(SkipReason::SizeMismatch {
                declared: declared as u64,
                actual: data.len() as u64,
            });
        }
        // A zero CRC means the writer did not compute one.
        if crc != 0 {
            let calculated = crc32fast::hash(data);
            if calculated != crc {
                return Err(SkipReason::BadCrc {
                    saved: crc,
                    calculated,
                });
            }
        }
        Ok(in_out)
    }
}

/// LZ4 frames through the `lz4` crate's safe `Decoder`. It allocates a
/// small staging buffer per chunk, which is fine: zstd is the codec that
/// recordings use, LZ4 only what other producers may write.
pub(super) fn lz4_decompress(
    src: &[u8],
    declared: usize,
    out: &mut Vec<u8>,
) -> Result<(), SkipReason> {
    let failed = |e: std::io::Error| SkipReason::Decompress(format!("lz4: {e}"));
    let mut decoder = lz4::Decoder::new(src).map_err(failed)?;
    out.clear();
    out.reserve(declared);
    // One byte past the declared size is enough to see a chunk that lies.
    (&mut decoder)
        .take(declared as u64 + 1)
        .read_to_end(out)
        .map_err(failed)?;
    if out.len() > declared {
        return Err(SkipReason::Decompress(format!(
            "lz4: the frame holds more than the declared {declared} bytes"
        )));
    }
    let (rest, finished) = decoder.finish();
    finished.map_err(|_| {
        SkipReason::Decompress(format!(
            "lz4: frame incomplete after {} of {} bytes, {} of {declared} bytes out",
            src.len() - rest.len(),
            src.len(),
            out.len()
        ))
    })
}

pub(super) struct Job {
    pub(super) codec: ChunkCodec,
    pub(super) declared: usize,
    pub(super) crc: u32,
    pub(super) input: Vec<u8>,
    pub(super) output: Vec<u8>,
    /// The chunk's records as the worker found them, so the calling thread
    /// does not parse records or CDR (it runs the measurement core).
    pub(super) pre: Vec<Predecoded>,
    pub(super) prewalked: bool,
    /// Unpacked by the calling thread, into [`UnpackPool::local_out`], and
    /// not split: it walks the chunk from its own cache.
    pub(super) stolen: bool,
    /// [`WalkCtx::foreign_mask`] when the chunk was handed on.
    pub(super) foreign: u64,
}

pub(super) struct Done {
    pub(super) job: Job,
    pub(super) result: Result<bool, SkipReason>,
}

impl Job {
    pub(super) fn unpack(mut self, decoders: &mut Decoders) -> Done {
        // A panic in a decoder must not leave the reader waiting forever for
        // this chunk: it becomes a skipped chunk, and the decoders start over.
        let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            let in_out = decoders.unpack(
                self.codec,
                &self.input,
                self.declared,
                self.crc,
                &mut self.output,
            )?;
            let data = if in_out { &self.output } else { &self.input };
            self.prewalked = !self.stolen && prewalk(data, &mut self.pre, self.foreign);
            Ok(in_out)
        }))
        .unwrap_or_else(|_| {
            *decoders = Decoders::default();
            Err(SkipReason::Decompress("decoder panicked".into()))
        });
        Done { job: self, result }
    }
}

/// Chunks waiting to be unpacked, oldest first, tagged with their sequence number.
#[derive(Default)]
pub(super) struct JobQueue {
    pub(super) jobs: VecDeque<(u64, Job)>,
    pub(super) closed: bool,
}

#[derive(Default)]
pub(super) struct WorkQueue {
    pub(super) queue: Mutex<JobQueue>,
    pub(super) wake: Condvar,
}

impl WorkQueue {
    pub(super) fn lock(&self) -> MutexGuard<'_, JobQueue> {
        // Nothing panics while holding the lock, and the queue stays
        // consistent even if something did.
        self.queue.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// Workers and the calling thread take jobs from one queue in file order;
/// the calling thread walks the results in file order and takes a job
/// itself only when the oldest chunk is not ready, so the workers are never
/// starved and a heavy `visit` keeps decompression off the calling thread.
pub(super) struct UnpackPool {
    pub(super) shared: Arc<WorkQueue>,
    pub(super) workers: Vec<JoinHandle<()>>,
    pub(super) done: Receiver<(u64, Done)>,
    /// Chunk offset and result per in-flight chunk; index 0 is `next_walk`.
    pub(super) ring: VecDeque<(u64, Option<Done>)>,
    pub(super) next_walk: u64,
    pub(super) max_in_flight: usize,
    /// Buffers of walked chunks, reused whole so that each keeps the
    /// capacity of its role (a compressed chunk, a decompressed one, its
    /// records) and steady state allocates nothing.
    pub(super) pool: VecDeque<(Vec<u8>, Vec<u8>, Vec<Predecoded>)>,
    pub(super) local: Decoders,
    /// The output buffer of the chunks this thread unpacks itself. Were it
    /// one of the shared sets, a worker would later decompress into lines
    /// this thread had written and read, and each of its stores would first
    /// take the line from this core. Measured in interleaved runs of
    /// `/usr/bin/time chainrig replay FILE --threads 2 --quiet` on the
    /// benchmarks' recording: with a buffer of its own the calling thread
    /// unpacks fewer of the chunks itself and the replay takes less wall and
    /// CPU time, by much in a slow spell of the machine and a little
    /// otherwise (figures: benches/README.md).
    pub(super) local_out: Vec<u8>,
    pub(super) path: PathBuf,
}

impl UnpackPool {
    pub(super) fn new(n: usize, max_in_flight: usize, path: &Path) -> Result<Self, RecordError> {
        let shared = Arc::new(WorkQueue::default());
        let (done_tx, done) = mpsc::channel::<(u64, Done)>();
        let mut workers = Vec::with_capacity(n);
        for i in 0..n {
            let shared = Arc::clone(&shared);
            let done_tx = done_tx.clone();
            let handle = std::thread::Builder::new()
                .name(format!("mcap-unpack-{i}"))
                .spawn(move || {
                    let mut decoders = Decoders::default();
                    loop {
                        let (seq, job) = {
                            let mut q = shared.lock();
                            loop {
                                if let Some(j) = q.jobs.pop_front() {
                                    break j;
                                }
                                if q.closed {
                                    return;
                                }
                                q = shared.wake.wait(q).unwrap_or_else(|e| e.into_inner());
                            }
                        };
                        if done_tx.send((seq, job.unpack(&mut decoders))).is_err() {
                            return;
                        }
                    }
                });
            match handle {
                Ok(h) => workers.push(h),
                Err(source) => {
                    return Err(RecordError::Workers {
                        path: path.to_owned(),
                        reason: format!("cannot start one: {source}"),
                    });
                }
            }
        }
        Ok(Self {
            shared,
            workers,
            done,
            ring: VecDeque::with_capacity(max_in_flight),
            next_walk: 0,
            max_in_flight,
            pool: VecDeque::new(),
            local: Decoders::default(),
            local_out: Vec::new(),
            path: path.to_owned(),
        })
    }

    pub(super) fn died(&self) -> RecordError {
        RecordError::Workers {
            path: self.path.clone(),
            reason: "all stopped with chunks unanswered".into(),
        }
    }

    pub(super) fn store(&mut self, seq: u64, done: Done) {
        let i = usize::try_from(seq - self.next_walk).expect("in-flight index fits");
        self.ring[i].1 = Some(done);
    }

    pub(super) fn submit(&mut self, chunk: &RawChunk<'_>, foreign: u64) {
        // The oldest spare set: the one walked longest ago is the least
        // likely to be still in this thread's cache.
        let (mut input, output, pre) = self.pool.pop_front().unwrap_or_default();
        input.clear();
        input.extend_from_slice(chunk.records);
        let job = Job {
            codec: chunk.codec,
            declared: chunk.uncompressed_size,
            crc: chunk.crc,
            input,
            output,
            pre,
            prewalked: false,
            stolen: false,
            foreign,
        };
        let seq = self.next_walk + self.ring.len() as u64;
        self.ring.push_back((chunk.at, None));
        self.shared.lock().jobs.push_back((seq, job));
        self.shared.wake.notify_one();
    }

    /// Makes progress on the oldest chunk: walks it if it is ready, else
    /// unpacks the oldest job nobody has started if the workers are
    /// behind, else waits for a worker.
    pub(super) fn step<E, F>(&mut self, ctx: &mut WalkCtx, visit: &mut F) -> Result<(), E>
    where
        E: From<RecordError>,
        F: FnMut(Item<'_>) -> Result<(), E>,
    {
        while let Ok((seq, done)) = self.done.try_recv() {
            self.store(seq, done);
        }
        match self.ring.front_mut() {
            None => return Ok(()),
            Some((at, slot @ Some(_))) => {
                let at = *at;
                let Done { mut job, result } = slot.take().expect("matched Some");
                self.ring.pop_front();
                self.next_walk += 1;
                let walked = match result {
                    Ok(in_out) => {
                        ctx.report.chunks_read += 1;
                        let data = if in_out {
                            &job.output[..]
                        } else {
                            &job.input[..]
                        };
                        if job.prewalked {
                            ctx.walk_prewalked(data, &job.pre, at, visit)
                        } else {
                            ctx.walk_chunk(data, at, visit)
                        }
                    }
                    Err(reason) => {
                        ctx.skip_chunk(at, reason);
                        Ok(())
                    }
                };
                if job.stolen {
                    std::mem::swap(&mut job.output, &mut self.local_out);
                }
                self.pool.push_back((job.input, job.output, job.pre));
                return walked;
            }
            Some((_, None)) => {}
        }
        // Take a job only when the workers are saturated: if one of them is
        // about to finish the oldest chunk, unpacking another here would
        // delay walking it by a whole chunk while that worker sits idle.
        let stolen = {
            let mut q = self.shared.lock();
            if q.jobs.len() > self.workers.len() {
                q.jobs.pop_front()
            } else {
                None
            }
        };
        if let Some((seq, mut job)) = stolen {
            job.stolen = true;
            std::mem::swap(&mut job.output, &mut self.local_out);
            let done = job.unpack(&mut self.local);
            self.store(seq, done);
            return Ok(());
        }
        match self.done.recv() {
            Ok((seq, done)) => {
                self.store(seq, done);
                Ok(())
            }
            Err(_) => Err(self.died().into()),
        }
    }
}

impl Drop for UnpackPool {
    /// Closing the queue lets each worker finish its job and exit.
    fn drop(&mut self) {
        self.shared.lock().closed = true;
        self.shared.wake.notify_all();
        for h in self.workers.drain(..) {
            // Worker bodies catch decoder panics; there is nothing else to report.
            let _ = h.join();
        }
    }
}

pub(super) enum Engine {
    Inline(Inline),
    Pipelined(UnpackPool),
}

pub(super) struct Inline {
    pub(super) decoders: Decoders,
    pub(super) out: Vec<u8>,
}

impl Engine {
    pub(super) fn submit<E, F>(
        &mut self,
        ctx: &mut WalkCtx,
        chunk: RawChunk<'_>,
        visit: &mut F,
    ) -> Result<(), E>
    where
        E: From<RecordError>,
        F: FnMut(Item<'_>) -> Result<(), E>,
    {
        match self {
            Engine::Inline(inline) => {
                match inline.decoders.unpack(
                    chunk.codec,
                    chunk.records,
                    chunk.uncompressed_size,
                    chunk.crc,
                    &mut inline.out,
                ) {
                    Ok(in_out) => {
                        let data = if in_out {
                            &inline.out[..]
                        } else {
                            chunk.records
                        };
                        ctx.report.chunks_read += 1;
                        ctx.walk_chunk(data, chunk.at, visit)
                    }
                    Err(reason) => {
                        ctx.skip_chunk(chunk.at, reason);
                        Ok(())
                    }
                }
            }
            Engine::Pipelined(p) => {
                while p.ring.len() >= p.max_in_flight {
                    p.step(ctx, visit)?;
                }
                p.submit(&chunk, ctx.foreign_mask());
                Ok(())
            }
        }
    }

    /// Walks every chunk still in flight, so that what comes next in the file
    /// is visited after them.
    pub(super) fn drain<E, F>(&mut self, ctx: &mut WalkCtx, visit: &mut F) -> Result<(), E>
    where
        E: From<RecordError>,
        F: FnMut(Item<'_>) -> Result<(), E>,
    {
        if let Engine::Pipelined(p) = self {
            while !p.ring.is_empty() {
                p.step(ctx, visit)?;
            }
        }
        Ok(())
    }
}
