//! The recorder's writer on a thread of its own: the caller only copies each sample out of
//! shared memory (whose queues are bounded) and hands the copy over; the thread encodes and
//! compresses (a zstd chunk takes milliseconds, during which a lockstep run publishes dozens
//! of frames). The hand-over queue is unbounded: the writer may lag behind for a chunk, the
//! shared-memory queues must not.

use std::collections::BTreeMap;
use std::thread::JoinHandle;

use crossbeam::channel::{Receiver, Sender};
use trifocal_msgs::{Header, ImageHeader, Message, Topic};

use crate::{McapWriter, TopicCount};

/// A sample copied out of shared memory, on its way to the file.
enum Copied {
    Message {
        topic: Topic,
        header: Header,
        /// The message as CDR, ready for the file.
        cdr: Vec<u8>,
    },
    Image {
        topic: Topic,
        header: ImageHeader,
        pixels: Vec<u8>,
    },
}

/// What the thread returns: messages written per topic, or why it stopped.
type Written = Result<BTreeMap<&'static str, TopicCount>, String>;

/// An [`McapWriter`] on its own thread.
pub struct BackgroundWriter {
    queue: Option<Sender<Copied>>,
    thread: Option<JoinHandle<Written>>,
}

/// The thread stopped before the end (its error: a full disk...).
#[derive(Debug, thiserror::Error)]
#[error("the recording's writer stopped: {0}")]
pub struct WriterStopped(pub String);

impl BackgroundWriter {
    /// Starts the thread, which owns `file` from now on.
    pub fn start(file: McapWriter) -> std::io::Result<Self> {
        let (queue, copies) = crossbeam::channel::unbounded();
        let thread = std::thread::Builder::new()
            .name("mcap-writer".into())
            .spawn(move || {
                lower_priority();
                write_all(file, copies)
            })?;
        Ok(Self {
            queue: Some(queue),
            thread: Some(thread),
        })
    }

    fn send(&mut self, copy: Copied) -> Result<(), WriterStopped> {
        let sent = self.queue.as_ref().is_some_and(|q| q.send(copy).is_ok());
        if sent { Ok(()) } else { Err(self.stopped()) }
    }

    /// The thread's error, once it has ended early.
    fn stopped(&mut self) -> WriterStopped {
        self.queue = None;
        match self.thread.take().map(JoinHandle::join) {
            Some(Ok(Err(e))) => WriterStopped(e),
            Some(Err(_)) => WriterStopped("it panicked".into()),
            _ => WriterStopped("it has already finished".into()),
        }
    }

    /// `Err` once the thread has stopped on an error: the caller should stop too.
    pub fn check(&mut self) -> Result<(), WriterStopped> {
        match &self.thread {
            Some(t) if t.is_finished() => Err(self.stopped()),
            Some(_) => Ok(()),
            None => Err(WriterStopped("it has already finished".into())),
        }
    }

    /// A copy of `m` for the file, encoded as it is copied (the one copy out of shared memory).
    pub fn message<M: Message>(&mut self, m: &M) -> Result<(), WriterStopped> {
        let mut cdr = Vec::with_capacity(4 + size_of::<M>());
        crate::schema::encode(m, &mut cdr);
        self.send(Copied::Message {
            topic: M::TOPIC,
            header: *m.header(),
            cdr,
        })
    }

    /// A copy of an image of `topic` for the file.
    pub fn image(
        &mut self,
        topic: Topic,
        header: &ImageHeader,
        pixels: &[u8],
    ) -> Result<(), WriterStopped> {
        self.send(Copied::Image {
            topic,
            header: *header,
            pixels: pixels.to_vec(),
        })
    }

    /// Closes the queue, waits for the thread to write what is left and finish the file.
    pub fn finish(mut self) -> Result<BTreeMap<&'static str, TopicCount>, WriterStopped> {
        self.queue = None;
        match self.thread.take().map(JoinHandle::join) {
            Some(Ok(written)) => written.map_err(WriterStopped),
            Some(Err(_)) => Err(WriterStopped("it panicked".into())),
            None => Err(WriterStopped("it has already finished".into())),
        }
    }
}

/// The writer thread yields to the pipeline: its lag costs memory for a while, the loop's
/// does not wait for it. Nice 10 (a Linux thread has a nice value of its own:
/// `setpriority(PRIO_PROCESS, 0)` sets the calling thread's); a failure leaves it as it was.
fn lower_priority() {
    // SAFETY: setpriority(2) with the calling thread as target reads and writes no memory.
    let _ = unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, 10) };
}

/// The thread: every copy into the file, then the summary and the footer.
fn write_all(mut file: McapWriter, copies: Receiver<Copied>) -> Written {
    for copy in copies {
        let written = match copy {
            Copied::Message { topic, header, cdr } => file.write_encoded(topic, &header, &cdr),
            Copied::Image {
                topic,
                header,
                pixels,
            } => file.write_image(topic, &header, &pixels),
        };
        written.map_err(|e| e.to_string())?;
    }
    file.finish().map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::RunLog;

    #[test]
    fn what_the_thread_writes_is_what_was_handed_over_in_order() {
        let dir = std::env::temp_dir().join(format!("trifocal-bg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("run.mcap");
        let topics = [trifocal_msgs::VelocityCommand::TOPIC];
        let file = McapWriter::create(&path, &topics, &BTreeMap::new()).unwrap();
        let mut w = BackgroundWriter::start(file).unwrap();
        let mut sent = Vec::new();
        for seq in 0..5000u64 {
            let mut c = trifocal_msgs::VelocityCommand::zeroed();
            c.header.seq = seq;
            c.header.publish_ns = 1 + seq;
            c.v_mps = seq as f64 * 1e-3;
            w.message(&c).unwrap();
            sent.push(c);
        }
        w.check().unwrap();
        let counts = w.finish().unwrap();
        assert_eq!(counts["velocity_command"].messages, 5000);
        let log = RunLog::open(&path).unwrap();
        let read: Vec<&[u8]> = log.messages.iter().map(|r| r.payload.as_bytes()).collect();
        let want: Vec<&[u8]> = sent.iter().map(|m| m.as_bytes()).collect();
        assert_eq!(read, want);
        // A topic the file has no channel for stops the thread, and the caller hears why.
        let file = McapWriter::create(&path, &topics, &BTreeMap::new()).unwrap();
        let mut w = BackgroundWriter::start(file).unwrap();
        w.message(&trifocal_msgs::Telemetry::zeroed()).unwrap();
        let e = loop {
            if let Err(e) = w.check() {
                break e;
            }
            std::thread::yield_now();
        };
        assert!(
            e.to_string()
                .contains("telemetry is not a topic of this recording"),
            "{e}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
