//! Real-time settings of the control thread: SCHED_FIFO priority, CPU pinning, locked
//! and prefaulted memory. Applied once at start-up, before the loop runs; each setting
//! that fails is an error naming the setting and the OS error (the daemon decides whether
//! that is fatal, see `RtSettings::required`).

use serde::Deserialize;

/// What the operator asked for in `[rt]` of the daemon config.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RtSettings {
    /// SCHED_FIFO priority 1..=99 for the RT thread; `None` keeps SCHED_OTHER.
    pub fifo_priority: Option<i32>,
    /// CPU index to pin the RT thread to; `None` lets the scheduler choose.
    pub cpu: Option<usize>,
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)` so no page of the process is swapped out.
    pub mlockall: bool,
    /// Bytes of stack to touch at start so the RT thread never page-faults on it.
    pub prefault_stack_bytes: usize,
    /// Fail start-up if a setting cannot be applied (true for a real robot); false only
    /// warns (development machines without privileges).
    pub required: bool,
}

impl Default for RtSettings {
    fn default() -> Self {
        Self {
            fifo_priority: None,
            cpu: None,
            mlockall: false,
            prefault_stack_bytes: 256 * 1024,
            required: false,
        }
    }
}

/// A setting the OS refused.
#[derive(Debug, thiserror::Error)]
pub enum RtError {
    /// The priority is outside 1..=99.
    #[error("rt.fifo_priority = {0} is outside 1..=99")]
    BadPriority(i32),
    /// `sched_setscheduler` failed.
    #[error("cannot set SCHED_FIFO priority {priority}: {source}")]
    Scheduler {
        /// Requested priority.
        priority: i32,
        /// OS error.
        source: std::io::Error,
    },
    /// `sched_setaffinity` failed.
    #[error("cannot pin the RT thread to CPU {cpu}: {source}")]
    Affinity {
        /// Requested CPU.
        cpu: usize,
        /// OS error.
        source: std::io::Error,
    },
    /// `mlockall` failed.
    #[error("mlockall failed: {0}")]
    Mlock(std::io::Error),
}

impl RtSettings {
    /// Checks values that need no OS call.
    pub fn validate(&self) -> Result<(), RtError> {
        match self.fifo_priority {
            Some(p) if !(1..=99).contains(&p) => Err(RtError::BadPriority(p)),
            _ => Ok(()),
        }
    }

    /// True if the thread will run under SCHED_FIFO.
    pub fn is_fifo(&self) -> bool {
        self.fifo_priority.is_some()
    }
}

/// Locks all current and future pages of the process in RAM.
pub fn lock_memory() -> Result<(), RtError> {
    // SAFETY: plain syscall with constant flags.
    let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if rc != 0 {
        return Err(RtError::Mlock(std::io::Error::last_os_error()));
    }
    Ok(())
}

/// Applies priority and affinity to the calling thread, then prefaults its stack.
/// Returns every error met (empty when all settings took effect).
pub fn apply_to_current_thread(settings: &RtSettings) -> Vec<RtError> {
    let mut errors = Vec::new();
    if let Some(cpu) = settings.cpu {
        // SAFETY: `set` is a zeroed cpu_set_t, CPU_SET writes inside it; the syscall
        // reads `size_of::<cpu_set_t>()` bytes from it.
        let rc = unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(cpu, &mut set);
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
        };
        if rc != 0 {
            errors.push(RtError::Affinity {
                cpu,
                source: std::io::Error::last_os_error(),
            });
        }
    }
    if let Some(priority) = settings.fifo_priority {
        let param = libc::sched_param {
            sched_priority: priority,
        };
        // SAFETY: valid sched_param for the calling thread (pid 0).
        let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
        if rc != 0 {
            errors.push(RtError::Scheduler {
                priority,
                source: std::io::Error::last_os_error(),
            });
        }
    }
    prefault_stack(settings.prefault_stack_bytes);
    errors
}

/// Touches `bytes` of stack below the current frame so later use never page-faults.
#[inline(never)]
pub fn prefault_stack(bytes: usize) {
    const CHUNK: usize = 16 * 1024;
    fn touch(remaining: usize) {
        let mut buf = [0u8; CHUNK];
        // Keep the writes: the compiler must not elide the buffer.
        std::hint::black_box(&mut buf);
        if remaining > CHUNK {
            touch(remaining - CHUNK);
        }
    }
    if bytes > 0 {
        touch(bytes);
    }
}

/// Current scheduling policy of the calling thread (`libc::SCHED_*`).
pub fn current_policy() -> i32 {
    // SAFETY: plain query of the calling thread.
    unsafe { libc::sched_getscheduler(0) }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn priority_outside_range_is_rejected() {
        let s = RtSettings {
            fifo_priority: Some(120),
            ..RtSettings::default()
        };
        assert!(matches!(s.validate(), Err(RtError::BadPriority(120))));
        assert!(RtSettings::default().validate().is_ok());
    }

    #[test]
    fn settings_parse_and_unknown_keys_fail() {
        let s: RtSettings = toml::from_str("fifo_priority = 80\ncpu = 1\nmlockall = true").unwrap();
        assert_eq!(s.fifo_priority, Some(80));
        assert_eq!(s.cpu, Some(1));
        assert!(toml::from_str::<RtSettings>("fifo_prio = 80").is_err());
    }

    #[test]
    fn pinning_to_a_cpu_that_does_not_exist_reports_the_cpu() {
        let handle = std::thread::spawn(|| {
            apply_to_current_thread(&RtSettings {
                cpu: Some(1023),
                prefault_stack_bytes: 64 * 1024,
                ..RtSettings::default()
            })
        });
        let errors = handle.join().unwrap();
        assert_eq!(errors.len(), 1);
        assert!(errors[0].to_string().contains("CPU 1023"));
    }
}
