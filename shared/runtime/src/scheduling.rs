//! Where and how a node's process is scheduled: the CPUs it may run on and
//! its scheduling class. Both are deployment choices, so they come from the
//! environment the launcher gives each node ([`CPUS_VAR`],
//! [`RT_PRIORITY_VAR`]) and [`crate::Runtime::open`] applies them before any
//! port opens; unset means the kernel's defaults. `rigcal run` sets them
//! per node from the node's `cpus` and `rt_priority` keys in
//! `pipeline.toml` (a node without them inherits the launcher's
//! environment).
//!
//! Why a node would set them (measured with `tools/transport-bench` on the
//! 2-vCPU development VM, see its docs): a wake-up that crosses CPUs costs
//! the notifier and the woken subscriber tens of microseconds each (an IPI
//! through the hypervisor), and under load a subscriber that the fair class
//! wakes has to wait for a full time slice of whatever else runs (ms).
//! Pinning a producer and its consumers to one CPU makes every wake-up local,
//! and `SCHED_FIFO` with the consumers one priority above their producer
//! makes the woken consumer run at once, preempting the producer's next
//! copy and everything in the fair class, then hand the CPU back when it
//! blocks again. Both need care on a shared CPU: a real-time node that
//! computes for long starves ordinary processes on its CPUs (the kernel's
//! real-time throttling still leaves them 5 %), so give it to nodes whose
//! work per wake-up is short.
//!
//! ```
//! let s = rigcal_runtime::Scheduling::parse(Some("0,2-3"), Some("20")).unwrap();
//! assert_eq!(s.cpus.as_deref(), Some(&[0, 2, 3][..]));
//! assert_eq!(s.realtime_priority, Some(20));
//! assert_eq!(s.env(), [("RIGCAL_CPUS", "0,2,3".to_string()), ("RIGCAL_RT_PRIORITY", "20".to_string())]);
//! ```

/// CPU list the node may run on, as `taskset -c` takes it: `0`, `0,2`,
/// `0-3`.
pub const CPUS_VAR: &str = "RIGCAL_CPUS";
/// `SCHED_FIFO` priority, 1 to 99 (needs `CAP_SYS_NICE` or a large enough
/// `RLIMIT_RTPRIO`).
pub const RT_PRIORITY_VAR: &str = "RIGCAL_RT_PRIORITY";

/// A node's CPU affinity and scheduling class.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Scheduling {
    /// The CPUs every thread of the process may run on; `None`: any.
    pub cpus: Option<Vec<usize>>,
    /// `SCHED_FIFO` at this priority; `None`: the ordinary fair class.
    pub realtime_priority: Option<u8>,
}

/// Why a scheduling request was refused.
#[derive(Debug, thiserror::Error)]
pub enum SchedulingError {
    #[error("{var}={value:?} is not a CPU list such as `0`, `0,2` or `0-3` ({why})")]
    /// A CPU list variable could not be parsed.
    BadCpuList {
        /// The environment variable.
        var: &'static str,
        /// Its value.
        value: String,
        /// What is wrong with it.
        why: String,
    },
    #[error("{var}={value:?} is not a real-time priority from 1 to 99")]
    /// A priority variable is not a number from 1 to 99.
    BadPriority {
        /// The environment variable.
        var: &'static str,
        /// Its value.
        value: String,
    },
    #[error("the kernel refused {what}: {source}")]
    /// The kernel refused the affinity or the priority (e.g. no `CAP_SYS_NICE`).
    Refused {
        /// What was asked (affinity or priority).
        what: String,
        /// The kernel's error.
        source: std::io::Error,
    },
}

impl Scheduling {
    /// Reads [`CPUS_VAR`] and [`RT_PRIORITY_VAR`]; unset or empty means the
    /// default.
    pub fn from_env() -> Result<Self, SchedulingError> {
        let get = |k| std::env::var(k).ok().filter(|v| !v.trim().is_empty());
        Self::parse(get(CPUS_VAR).as_deref(), get(RT_PRIORITY_VAR).as_deref())
    }

    /// Parses the two settings as they appear in the environment.
    pub fn parse(cpus: Option<&str>, priority: Option<&str>) -> Result<Self, SchedulingError> {
        let cpus = cpus.map(parse_cpu_list).transpose()?;
        let realtime_priority = priority
            .map(|v| match v.trim().parse::<u8>() {
                Ok(p @ 1..=99) => Ok(p),
                _ => Err(SchedulingError::BadPriority {
                    var: RT_PRIORITY_VAR,
                    value: v.to_string(),
                }),
            })
            .transpose()?;
        Ok(Self {
            cpus,
            realtime_priority,
        })
    }

    /// The environment that makes [`Scheduling::from_env`] return `self`,
    /// for a launcher to give a child.
    pub fn env(&self) -> Vec<(&'static str, String)> {
        let mut env = Vec::new();
        if let Some(cpus) = &self.cpus {
            let list: Vec<String> = cpus.iter().map(usize::to_string).collect();
            env.push((CPUS_VAR, list.join(",")));
        }
        if let Some(p) = self.realtime_priority {
            env.push((RT_PRIORITY_VAR, p.to_string()));
        }
        env
    }

    /// Whether nothing is asked for (no CPU list, no real-time priority).
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }

    /// Applies the settings to every thread of this process (threads it
    /// starts later inherit them).
    pub fn apply(&self) -> Result<(), SchedulingError> {
        if self.is_default() {
            return Ok(());
        }
        for tid in threads() {
            match self.apply_to(tid) {
                // A thread that ended since /proc listed it needs nothing.
                Err(SchedulingError::Refused { source, .. })
                    if source.raw_os_error() == Some(libc::ESRCH) => {}
                other => other?,
            }
        }
        Ok(())
    }

    fn apply_to(&self, tid: libc::pid_t) -> Result<(), SchedulingError> {
        if let Some(cpus) = &self.cpus {
            // SAFETY: cpu_set_t is plain bits; CPU_SET checks the index
            // against the set's size (parse_cpu_list bounds it too).
            let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
            for &c in cpus {
                unsafe { libc::CPU_SET(c, &mut set) };
            }
            let rc = unsafe {
                libc::sched_setaffinity(tid, std::mem::size_of::<libc::cpu_set_t>(), &set)
            };
            if rc != 0 {
                return Err(SchedulingError::Refused {
                    what: format!("CPU affinity {cpus:?}"),
                    source: std::io::Error::last_os_error(),
                });
            }
        }
        if let Some(p) = self.realtime_priority {
            let param = libc::sched_param {
                sched_priority: i32::from(p),
            };
            // SAFETY: a plain syscall on a thread id of this process.
            if unsafe { libc::sched_setscheduler(tid, libc::SCHED_FIFO, &param) } != 0 {
                return Err(SchedulingError::Refused {
                    what: format!(
                        "SCHED_FIFO priority {p} (needs CAP_SYS_NICE or RLIMIT_RTPRIO >= {p})"
                    ),
                    source: std::io::Error::last_os_error(),
                });
            }
        }
        Ok(())
    }
}

/// The thread ids of this process (just the caller when /proc is missing).
fn threads() -> Vec<libc::pid_t> {
    let mut tids: Vec<libc::pid_t> = std::fs::read_dir("/proc/self/task")
        .map(|d| {
            d.flatten()
                .filter_map(|e| e.file_name().to_str()?.parse().ok())
                .collect()
        })
        .unwrap_or_default();
    if tids.is_empty() {
        tids.push(0); // 0: the calling thread
    }
    tids
}

fn parse_cpu_list(value: &str) -> Result<Vec<usize>, SchedulingError> {
    let bad = |why: String| SchedulingError::BadCpuList {
        var: CPUS_VAR,
        value: value.to_string(),
        why,
    };
    let max = libc::CPU_SETSIZE as usize;
    let cpu = |s: &str| -> Result<usize, SchedulingError> {
        let c: usize = s
            .trim()
            .parse()
            .map_err(|_| bad(format!("{s:?} is not a CPU number")))?;
        if c >= max {
            return Err(bad(format!(
                "CPU {c} is beyond the kernel's limit of {max}"
            )));
        }
        Ok(c)
    };
    let mut cpus = Vec::new();
    for part in value.split(',') {
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b) = (cpu(a)?, cpu(b)?);
                if a > b {
                    return Err(bad(format!("the range {a}-{b} is backwards")));
                }
                cpus.extend(a..=b);
            }
            None => cpus.push(cpu(part)?),
        }
    }
    cpus.sort_unstable();
    cpus.dedup();
    Ok(cpus)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_lists_and_priorities_parse_strictly() {
        let s = Scheduling::parse(Some(" 3,0-1,1 "), None).unwrap();
        assert_eq!(s.cpus, Some(vec![0, 1, 3]));
        assert_eq!(s.realtime_priority, None);
        assert!(Scheduling::parse(None, None).unwrap().is_default());
        for bad in ["", "a", "1-", "3-1", "0,,1", "100000"] {
            let e = Scheduling::parse(Some(bad), None).unwrap_err();
            assert!(e.to_string().contains(CPUS_VAR), "{bad:?}: {e}");
        }
        for bad in ["0", "100", "-1", "x"] {
            let e = Scheduling::parse(None, Some(bad)).unwrap_err();
            assert!(e.to_string().contains(RT_PRIORITY_VAR), "{bad:?}: {e}");
        }
    }

    #[test]
    fn env_round_trips() {
        let s = Scheduling {
            cpus: Some(vec![1]),
            realtime_priority: Some(7),
        };
        let env = s.env();
        let get = |k: &str| env.iter().find(|(n, _)| *n == k).map(|(_, v)| v.as_str());
        assert_eq!(
            Scheduling::parse(get(CPUS_VAR), get(RT_PRIORITY_VAR)).unwrap(),
            s
        );
    }

    /// The CPUs thread `tid` (0: the caller) may run on, as the kernel
    /// reports them.
    fn affinity(tid: libc::pid_t) -> Vec<usize> {
        // SAFETY: cpu_set_t is plain bits, filled by the kernel.
        let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
        let size = std::mem::size_of::<libc::cpu_set_t>();
        assert_eq!(
            unsafe { libc::sched_getaffinity(tid, size, &mut set) },
            0,
            "sched_getaffinity({tid}): {}",
            std::io::Error::last_os_error()
        );
        (0..libc::CPU_SETSIZE as usize)
            .filter(|&c| unsafe { libc::CPU_ISSET(c, &set) })
            .collect()
    }

    /// Set in the child process that [`pinning_to_one_cpu_pins_every_thread`]
    /// starts: the CPU to pin to.
    const PIN_CHILD_VAR: &str = "RIGCAL_TEST_PIN_TO_CPU";

    /// Pins to one CPU, the last this test may use, and reads every
    /// thread's affinity back: exactly that CPU, also for a thread started
    /// afterwards. The pinning happens in a child process (this test binary
    /// run again for this test alone), so the tests running beside it keep
    /// their CPUs. Where only one CPU is allowed a no-op would pass; the
    /// test says so and still checks the read-back.
    #[test]
    fn pinning_to_one_cpu_pins_every_thread() {
        if let Ok(cpu) = std::env::var(PIN_CHILD_VAR) {
            let cpu: usize = cpu.parse().unwrap();
            // A second thread, alive while pinning, to show every thread
            // is pinned and not only the caller.
            let (stop, stopped) = std::sync::mpsc::channel::<()>();
            let (tid_tx, tid_rx) = std::sync::mpsc::channel();
            let other = std::thread::spawn(move || {
                tid_tx.send(unsafe { libc::gettid() }).unwrap();
                let _ = stopped.recv();
                affinity(0)
            });
            let other_tid = tid_rx.recv().unwrap();
            Scheduling::default().apply().unwrap();
            Scheduling {
                cpus: Some(vec![cpu]),
                realtime_priority: None,
            }
            .apply()
            .unwrap();
            for tid in threads() {
                assert_eq!(affinity(tid), [cpu], "thread {tid}");
            }
            assert_eq!(affinity(other_tid), [cpu], "the other thread");
            let later = std::thread::spawn(|| affinity(0)).join().unwrap();
            assert_eq!(later, [cpu], "a thread started after pinning");
            stop.send(()).unwrap();
            assert_eq!(other.join().unwrap(), [cpu]);
            return;
        }
        let allowed = affinity(0);
        let cpu = *allowed.last().expect("some CPU is allowed");
        if allowed.len() == 1 {
            eprintln!(
                "only CPU {cpu} is allowed here: pinning to it changes nothing, \
                 so this run checks the read-back only"
            );
        }
        let me = std::env::current_exe().unwrap();
        let o = std::process::Command::new(me)
            .args([
                "--exact",
                "scheduling::tests::pinning_to_one_cpu_pins_every_thread",
                "--nocapture",
                "--test-threads=1",
            ])
            .env(PIN_CHILD_VAR, cpu.to_string())
            .output()
            .unwrap();
        let out = String::from_utf8_lossy(&o.stdout);
        assert!(
            o.status.success() && out.contains("1 passed"),
            "pinning to CPU {cpu} of {allowed:?}:\n{out}\n{}",
            String::from_utf8_lossy(&o.stderr)
        );
        // The child's pinning stayed in the child.
        assert_eq!(affinity(0), allowed);
    }
}
