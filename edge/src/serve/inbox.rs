//! The bounded queue in front of a pipeline thread: a lane of frames that
//! drops its oldest when full (video: the newest frame matters most, and
//! every drop is counted) and a lane of commands that refuses new ones when
//! full (a user's request is never silently lost: the caller is told). The
//! thread takes commands before frames, so clicks are answered without
//! waiting behind video.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Condvar, Mutex, MutexGuard};

/// What the thread takes next.
pub enum Item<F, C> {
    /// A frame.
    Frame(F),
    /// A command.
    Command(C),
}

/// Why a command was not queued.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum Refused {
    /// The command lane is full.
    #[error("the queue is full")]
    Full,
    /// The thread has stopped.
    #[error("the pipeline has stopped")]
    Closed,
}

struct Lanes<F, C> {
    frames: VecDeque<F>,
    commands: VecDeque<C>,
    closed: bool,
}

/// A two-lane bounded queue (see the [module docs](self)).
pub struct Inbox<F, C> {
    lanes: Mutex<Lanes<F, C>>,
    ready: Condvar,
    frame_capacity: usize,
    command_capacity: usize,
    dropped: AtomicU64,
}

impl<F, C> Inbox<F, C> {
    /// An empty inbox holding at most `frames` frames and `commands`
    /// commands (each at least one).
    pub fn new(frames: usize, commands: usize) -> Self {
        Self {
            lanes: Mutex::new(Lanes {
                frames: VecDeque::new(),
                commands: VecDeque::new(),
                closed: false,
            }),
            ready: Condvar::new(),
            frame_capacity: frames.max(1),
            command_capacity: commands.max(1),
            dropped: AtomicU64::new(0),
        }
    }

    fn lock(&self) -> MutexGuard<'_, Lanes<F, C>> {
        // Every update leaves the lanes consistent.
        self.lanes.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Queues `frame`, dropping the oldest queued frame when the lane is
    /// full; a frame pushed after [`Inbox::close`] is dropped too.
    pub fn push_frame(&self, frame: F) {
        let mut lanes = self.lock();
        if lanes.closed {
            return;
        }
        if lanes.frames.len() == self.frame_capacity {
            lanes.frames.pop_front();
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
        lanes.frames.push_back(frame);
        self.ready.notify_one();
    }

    /// Queues `command` unless the lane is full or the inbox closed.
    pub fn push_command(&self, command: C) -> Result<(), Refused> {
        let mut lanes = self.lock();
        if lanes.closed {
            return Err(Refused::Closed);
        }
        if lanes.commands.len() == self.command_capacity {
            return Err(Refused::Full);
        }
        lanes.commands.push_back(command);
        self.ready.notify_one();
        Ok(())
    }

    /// The next command, else the oldest frame, waiting for one; `None`
    /// once closed (what was still queued is dropped with the inbox).
    pub fn pop(&self) -> Option<Item<F, C>> {
        let mut lanes = self.lock();
        loop {
            if lanes.closed {
                return None;
            }
            if let Some(command) = lanes.commands.pop_front() {
                return Some(Item::Command(command));
            }
            if let Some(frame) = lanes.frames.pop_front() {
                return Some(Item::Frame(frame));
            }
            lanes = self.ready.wait(lanes).unwrap_or_else(|e| e.into_inner());
        }
    }

    /// Stops the inbox: [`Inbox::pop`] returns `None` from now on.
    pub fn close(&self) {
        self.lock().closed = true;
        self.ready.notify_all();
    }

    /// Frames dropped because the lane was full.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_drop_oldest_commands_refuse_and_go_first() {
        let inbox: Inbox<u32, &str> = Inbox::new(2, 1);
        for f in 1..=3 {
            inbox.push_frame(f);
        }
        assert_eq!(inbox.dropped(), 1);
        inbox.push_command("click").unwrap();
        assert_eq!(inbox.push_command("again"), Err(Refused::Full));
        let order: Vec<String> = (0..3)
            .map(|_| match inbox.pop().unwrap() {
                Item::Frame(f) => f.to_string(),
                Item::Command(c) => c.to_string(),
            })
            .collect();
        assert_eq!(order, ["click", "2", "3"]);
        inbox.close();
        assert!(inbox.pop().is_none());
        assert_eq!(inbox.push_command("late"), Err(Refused::Closed));
    }

    #[test]
    fn pop_waits_for_a_push_from_another_thread() {
        let inbox = std::sync::Arc::new(Inbox::<u32, ()>::new(1, 1));
        let pusher = {
            let inbox = inbox.clone();
            std::thread::spawn(move || inbox.push_frame(7))
        };
        assert!(matches!(inbox.pop(), Some(Item::Frame(7))));
        pusher.join().unwrap();
    }
}
