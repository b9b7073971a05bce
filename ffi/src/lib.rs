//! The controller's end of the rig for C and C++ (`libhil_ffi.so`, `include/hil.h`): open a
//! run, wait for States, send the command answering one, close. The messages are the contract's
//! (`hil contract --json`): `hil_state` is [`State`] itself, and the header's mirror of it is
//! checked at compile time (size and offsets) and by the tests against the contract.
//!
//! Every function catches what could unwind and turns it into an error code and a message
//! ([`hil_last_error`]); nothing panics across the boundary. A link is used from one thread.

use std::ffi::{CStr, CString, c_char};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::time::Duration;

use hil_link::ipc::{DomainGuard, IpcOptions, join_domain};
use hil_link::link::{IpcLink, Link};
use hil_link::messages::{RotorCommand, State, flags, new_session};
use hil_link::topics::{RunId, Topics};
use hil_link::waiting::NUDGE_AFTER_NS;
use hil_loop::clock::monotonic_ns;

/// An open controller link. Its fields drop in order: the ports and the node, then the domain
/// guard (which removes the domain's last file once no node is left).
pub struct HilLink {
    link: IpcLink<RotorCommand, State>,
    /// Wake a sleeping plant after each command (not when `HIL_WAIT=spin`: it polls).
    notify: bool,
    /// Poll without sleeping while waiting for a State (`HIL_WAIT=spin`).
    spin: bool,
    /// Lockstep (`HIL_SYNC=lockstep`): every State in order; else the newest one waiting.
    in_order: bool,
    /// Free (`HIL_SYNC=free`): the plant notifies nobody, so a waiting link polls every
    /// [`FREE_POLL`] instead of sleeping on the event.
    free: bool,
    session: u64,
    seq: u64,
    plant_session: u64,
    last_state_seq: Option<u64>,
    error: CString,
    _domain: DomainGuard,
}

/// How often a free-mode link looks for a new State while it waits (ns).
const FREE_POLL_NS: u64 = 100_000;

/// Error codes (negative), also in hil.h.
pub const HIL_ERR_ARGUMENT: i32 = -1;
pub const HIL_ERR_IPC: i32 = -2;
pub const HIL_ERR_PANIC: i32 = -3;

fn cstr<'a>(p: *const c_char, what: &str) -> Result<Option<&'a str>, String> {
    if p.is_null() {
        return Ok(None);
    }
    // Safety: the caller passes a NUL-terminated string (hil.h says so) that outlives the call.
    unsafe { CStr::from_ptr(p) }
        .to_str()
        .map(Some)
        .map_err(|_| format!("{what} is not UTF-8"))
}

fn write_err(err: *mut c_char, len: usize, msg: &str) {
    if err.is_null() || len == 0 {
        return;
    }
    let bytes = msg.as_bytes();
    let n = bytes.len().min(len - 1);
    // Safety: the caller gave a buffer of `len` bytes; we write n + 1 <= len of them.
    unsafe {
        std::ptr::copy_nonoverlapping(bytes.as_ptr(), err.cast::<u8>(), n);
        *err.add(n) = 0;
    }
}

fn open(
    run_id: *const c_char,
    prefix: *const c_char,
    root: *const c_char,
) -> Result<Box<HilLink>, String> {
    let run_id: RunId = cstr(run_id, "run_id")?
        .unwrap_or("default")
        .parse()
        .map_err(|e: hil_link::topics::BadRunId| e.to_string())?;
    let ipc = IpcOptions {
        prefix: cstr(prefix, "iox2_prefix")?
            .unwrap_or(hil_link::ipc::DEFAULT_PREFIX)
            .to_owned(),
        root: cstr(root, "iox2_root")?
            .filter(|r| !r.is_empty())
            .map(str::to_owned),
    };
    let (guard, node) =
        join_domain("controller", &run_id.to_string(), &ipc).map_err(|e| e.to_string())?;
    let t = Topics::new(run_id);
    let link = IpcLink::open(
        node,
        (&t.rotor_cmd(), &t.rotor_cmd_event()),
        (&t.state(), &t.state_event()),
    )
    .map_err(|e| e.to_string())?;
    let spin = std::env::var("HIL_WAIT").is_ok_and(|w| w == "spin");
    let sync = std::env::var("HIL_SYNC").unwrap_or_else(|_| "lockstep".into());
    Ok(Box::new(HilLink {
        link,
        notify: !spin,
        spin,
        in_order: sync == "lockstep",
        free: sync == "free",
        session: new_session(),
        seq: 0,
        plant_session: 0,
        last_state_seq: None,
        error: CString::default(),
        _domain: guard,
    }))
}

/// Joins the run `run_id` (NULL: `default`) in the iceoryx2 domain `iox2_prefix` (NULL:
/// `iox2_`) and folder `iox2_root` (NULL or empty: iceoryx2's default) as its controller.
/// NULL on failure, with the message in `err` (`err_len` bytes, NUL-terminated).
///
/// # Safety
/// The strings are NUL-terminated or NULL; `err` has `err_len` writable bytes or is NULL.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hil_controller_open(
    run_id: *const c_char,
    iox2_prefix: *const c_char,
    iox2_root: *const c_char,
    err: *mut c_char,
    err_len: usize,
) -> *mut HilLink {
    match catch_unwind(|| open(run_id, iox2_prefix, iox2_root)) {
        Ok(Ok(link)) => Box::into_raw(link),
        Ok(Err(msg)) => {
            write_err(err, err_len, &msg);
            std::ptr::null_mut()
        }
        Err(_) => {
            write_err(err, err_len, "hil_controller_open panicked");
            std::ptr::null_mut()
        }
    }
}

impl HilLink {
    fn fail(&mut self, msg: String) -> i32 {
        self.error = CString::new(msg.replace('\0', " ")).unwrap_or_default();
        HIL_ERR_IPC
    }

    /// Whether `s` is a State to answer: valid, of the plant's session, newer than the last.
    fn admit(&mut self, s: &State) -> bool {
        if s.flags & flags::INVALID != 0 || s.check().is_err() {
            return false;
        }
        if s.session != self.plant_session {
            self.plant_session = s.session;
            self.last_state_seq = None;
        }
        if self.last_state_seq.is_some_and(|last| s.seq <= last) {
            return false;
        }
        self.last_state_seq = Some(s.seq);
        true
    }

    fn wait_state(&mut self, out: &mut State, timeout_ns: u64) -> i32 {
        let start = monotonic_ns();
        let deadline = start.saturating_add(timeout_ns);
        // A spinner does not wake the plant with each command; a State that has not come by
        // then may be waiting for a plant asleep on the last command's event: wake it once.
        let mut nudge_at = (self.spin && !self.free).then(|| start.saturating_add(NUDGE_AFTER_NS));
        loop {
            let mut got = false;
            loop {
                match self.link.receive() {
                    Ok(Some(s)) => {
                        if self.admit(&s) {
                            *out = s;
                            got = true;
                            if self.in_order {
                                return 1;
                            }
                        }
                    }
                    Ok(None) => break,
                    Err(e) => return self.fail(e.to_string()),
                }
            }
            if got {
                return 1;
            }
            let now = monotonic_ns();
            if now >= deadline {
                return 0;
            }
            if self.spin {
                if nudge_at.is_some_and(|at| now >= at) {
                    nudge_at = None;
                    if let Err(e) = self.link.wake_peer() {
                        return self.fail(e.to_string());
                    }
                }
                std::hint::spin_loop();
                continue;
            }
            let left = deadline - now;
            if self.free {
                std::thread::sleep(Duration::from_nanos(left.min(FREE_POLL_NS)));
            } else if let Err(e) = self.link.wait(Duration::from_nanos(left.min(10_000_000))) {
                return self.fail(e.to_string());
            }
        }
    }

    fn send(&mut self, s: &State, omega: [f64; 4], compute_ns: u64) -> i32 {
        let cmd = RotorCommand {
            seq: self.seq,
            session: self.session,
            sim_time: s.sim_time,
            publish_ns: monotonic_ns(),
            flags: 0,
            _reserved: 0,
            omega,
            state_seq: s.seq,
            state_session: s.session,
            state_publish_ns: s.publish_ns,
            compute_ns,
        };
        if let Err(e) = self.link.send(cmd) {
            return self.fail(e.to_string());
        }
        if self.notify
            && let Err(e) = self.link.wake_peer()
        {
            return self.fail(e.to_string());
        }
        self.seq += 1;
        0
    }
}

/// Waits up to `timeout_ns` for the next State to answer and copies it into `out`: 1 got one,
/// 0 timed out, < 0 an error ([`hil_last_error`]). With `HIL_SYNC=lockstep` (or unset) at open,
/// every State in order (a lockstep plant wants each requested one answered); with `free` or
/// `triggered`, the newest one waiting (newest-sample semantics). States that are invalid, not
/// finite, out of range, replayed or older than one already taken are skipped. Polls without
/// sleeping when `HIL_WAIT=spin`, every 100 µs in free mode (the plant wakes nobody then), else
/// sleeps on the plant's event.
///
/// # Safety
/// `link` is from [`hil_controller_open`] and not closed; `out` points to a `hil_state`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hil_wait_state(
    link: *mut HilLink,
    out: *mut State,
    timeout_ns: u64,
) -> i32 {
    if link.is_null() || out.is_null() {
        return HIL_ERR_ARGUMENT;
    }
    // Safety: both are valid and unaliased for the call (the caller's contract above).
    let (l, o) = unsafe { (&mut *link, &mut *out) };
    catch_unwind(AssertUnwindSafe(|| l.wait_state(o, timeout_ns))).unwrap_or(HIL_ERR_PANIC)
}

/// Publishes the RotorCommand answering `answered` (its `seq`, `session` and `publish_ns`
/// echoed) with the rotor speeds `omega` (rad/s) and the compute time `compute_ns`, and wakes
/// the plant: 0 ok, < 0 an error. The plant refuses non-finite or out-of-range speeds.
///
/// # Safety
/// `link` is open; `answered` points to a `hil_state`, `omega` to 4 doubles.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hil_send_command(
    link: *mut HilLink,
    answered: *const State,
    omega: *const f64,
    compute_ns: u64,
) -> i32 {
    if link.is_null() || answered.is_null() || omega.is_null() {
        return HIL_ERR_ARGUMENT;
    }
    // Safety: as documented above.
    let (l, s, w) = unsafe {
        (
            &mut *link,
            &*answered,
            std::ptr::read_unaligned(omega.cast::<[f64; 4]>()),
        )
    };
    catch_unwind(AssertUnwindSafe(|| l.send(s, w, compute_ns))).unwrap_or(HIL_ERR_PANIC)
}

/// The message of the link's last error ("" if none); valid until the next call on the link.
///
/// # Safety
/// `link` is open or NULL.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hil_last_error(link: *mut HilLink) -> *const c_char {
    static NULL_LINK: &CStr = c"the link is NULL";
    if link.is_null() {
        return NULL_LINK.as_ptr();
    }
    // Safety: open link.
    unsafe { (*link).error.as_ptr() }
}

/// CLOCK_MONOTONIC in ns: the clock of every process of the rig.
#[unsafe(no_mangle)]
pub extern "C" fn hil_now_ns() -> u64 {
    monotonic_ns()
}

/// Leaves the run and frees the link (NULL is ignored).
///
/// # Safety
/// `link` is from [`hil_controller_open`] and not used after.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hil_close(link: *mut HilLink) {
    if !link.is_null() {
        // Safety: made by Box::into_raw in hil_controller_open, closed once.
        let b = unsafe { Box::from_raw(link) };
        let _ = catch_unwind(AssertUnwindSafe(move || drop(b)));
    }
}
