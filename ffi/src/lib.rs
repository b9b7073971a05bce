//! The controller's end of the rig for C and C++ (`libhil_ffi.so`, `include/hil.h`): open a
//! run, wait for its messages, send the answer to one, close. The messages are the contract's
//! (`hil contract --json`): `hil_state` is [`State`] itself and `hil_signals` is [`Signals`]
//! itself, and the header's mirrors of them are checked at compile time (size and offsets, on
//! both sides of the boundary) and by the tests against the contract.
//!
//! A link speaks one pair of messages: the quadrotor's (State in, RotorCommand out:
//! [`hil_controller_open`]) or a model's (Signals both ways, named by the run's
//! `HIL_MODEL_OUTPUTS` and `HIL_MODEL_INPUTS`: [`hil_model_controller_open`]); both wait, admit
//! and answer alike (one `Core`), by the protocol of docs/contract.md.
//!
//! Every function catches what could unwind and turns it into an error code and a message
//! ([`hil_last_error`]); nothing panics across the boundary. A link is used from one thread.

use std::ffi::{CStr, CString, c_char, c_int};
use std::mem::offset_of;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::time::Duration;

use hil_link::ipc::{DomainGuard, IpcOptions, join_domain};
use hil_link::link::{IpcLink, Link};
use hil_link::messages::{RotorCommand, State, flags, new_session};
use hil_link::signals::{MAX_SIGNALS, SignalNames, Signals};
use hil_link::topics::{RunId, Topics};
use hil_link::waiting::NUDGE_AFTER_NS;
use hil_loop::clock::monotonic_ns;

// hil.h's `hil_signals` and `HIL_MAX_SIGNALS` assert these very numbers on the C side.
const _: () = {
    assert!(MAX_SIGNALS == 48);
    assert!(size_of::<Signals>() == 472);
    assert!(align_of::<Signals>() == 8);
    assert!(offset_of!(Signals, sim_time) == 24);
    assert!(offset_of!(Signals, flags) == 40);
    assert!(offset_of!(Signals, count) == 44);
    assert!(offset_of!(Signals, layout) == 48);
    assert!(offset_of!(Signals, answer_seq) == 56);
    assert!(offset_of!(Signals, answer_session) == 64);
    assert!(offset_of!(Signals, answer_publish_ns) == 72);
    assert!(offset_of!(Signals, compute_ns) == 80);
    assert!(offset_of!(Signals, values) == 88);
};

/// An open controller link. Its fields drop in order: the ports and the node, then the domain
/// guard (which removes the domain's last file once no node is left).
pub struct HilLink {
    ends: Ends,
    core: Core,
    _domain: DomainGuard,
}

/// The link's ports: the quadrotor's message pair, or a model's with the run's names.
enum Ends {
    Quadrotor(IpcLink<RotorCommand, State>),
    Model {
        link: IpcLink<Signals, Signals>,
        names: SignalNames,
    },
}

/// How a link waits and answers, and what it has taken: the same for either message pair.
struct Core {
    /// Wake a sleeping plant after each answer (not when `HIL_WAIT=spin`: it polls).
    notify: bool,
    /// Poll without sleeping while waiting (`HIL_WAIT=spin`).
    spin: bool,
    /// Lockstep (`HIL_SYNC=lockstep`): every message in order; else the newest one waiting.
    in_order: bool,
    /// Free (`HIL_SYNC=free`): the plant notifies nobody, so a waiting link polls every
    /// [`FREE_POLL_NS`] instead of sleeping on the event.
    free: bool,
    session: u64,
    seq: u64,
    plant_session: u64,
    last_seq: Option<u64>,
    /// Messages refused as broken (not finite, out of range, another layout or count), and
    /// why the last one was.
    rejected: u64,
    why_rejected: String,
    error: CString,
}

/// How often a free-mode link looks for a new message while it waits (ns).
const FREE_POLL_NS: u64 = 100_000;

/// Error codes (negative), also in hil.h.
pub const HIL_ERR_ARGUMENT: i32 = -1;
pub const HIL_ERR_IPC: i32 = -2;
pub const HIL_ERR_PANIC: i32 = -3;

/// A message a link takes from the plant: what its admission reads.
trait Taken: Copy {
    fn session(&self) -> u64;
    fn seq(&self) -> u64;
    fn flags(&self) -> u32;
}

impl Taken for State {
    fn session(&self) -> u64 {
        self.session
    }
    fn seq(&self) -> u64 {
        self.seq
    }
    fn flags(&self) -> u32 {
        self.flags
    }
}

impl Taken for Signals {
    fn session(&self) -> u64 {
        self.session
    }
    fn seq(&self) -> u64 {
        self.seq
    }
    fn flags(&self) -> u32 {
        self.flags
    }
}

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

/// Copies `msg` into the caller's buffer of `len` bytes, cut to fit, NUL-terminated.
fn write_str(buf: *mut c_char, len: usize, msg: &str) {
    if buf.is_null() || len == 0 {
        return;
    }
    let bytes = msg.as_bytes();
    let n = bytes.len().min(len - 1);
    // Safety: the caller gave a buffer of `len` bytes; we write n + 1 <= len of them.
    unsafe {
        std::ptr::copy_nonoverlapping(bytes.as_ptr(), buf.cast::<u8>(), n);
        *buf.add(n) = 0;
    }
}

/// The run and the iceoryx2 domain a link joins (`join_domain`, then its ports).
fn domain(
    run_id: *const c_char,
    prefix: *const c_char,
    root: *const c_char,
) -> Result<(RunId, IpcOptions), String> {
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
    Ok((run_id, ipc))
}

fn open(
    run_id: *const c_char,
    prefix: *const c_char,
    root: *const c_char,
) -> Result<Box<HilLink>, String> {
    let (run_id, ipc) = domain(run_id, prefix, root)?;
    let (guard, node) =
        join_domain("controller", &run_id.to_string(), &ipc).map_err(|e| e.to_string())?;
    let t = Topics::new(run_id);
    let link = IpcLink::open(
        node,
        (&t.rotor_cmd(), &t.rotor_cmd_event()),
        (&t.state(), &t.state_event()),
    )
    .map_err(|e| e.to_string())?;
    Ok(Box::new(HilLink {
        ends: Ends::Quadrotor(link),
        core: Core::from_env(),
        _domain: guard,
    }))
}

/// The run's names: `given` (comma-separated), or the environment variable `var` if NULL.
fn names_list(given: *const c_char, what: &str, var: &str) -> Result<String, String> {
    let (list, why) = match cstr(given, what)? {
        Some(s) => (s.to_owned(), format!("the {what} given name no signal")),
        None => (
            std::env::var(var).unwrap_or_default(),
            format!("{var} is not set or empty"),
        ),
    };
    if list.split(',').all(|n| n.trim().is_empty()) {
        return Err(format!(
            "{why}: a model's controller needs the run's signal names, comma-separated \
             (`hil run --fmu` sets {var}; `hil contract --fmu MODEL.fmu` prints them)"
        ));
    }
    Ok(list)
}

fn open_model(
    run_id: *const c_char,
    prefix: *const c_char,
    root: *const c_char,
    outputs: *const c_char,
    inputs: *const c_char,
) -> Result<Box<HilLink>, String> {
    // The names before joining: a run of names that cannot be is not joined at all.
    let outputs = names_list(outputs, "outputs", "HIL_MODEL_OUTPUTS")?;
    let inputs = names_list(inputs, "inputs", "HIL_MODEL_INPUTS")?;
    let names = SignalNames::parse(&outputs, &inputs).map_err(|e| e.to_string())?;
    let (run_id, ipc) = domain(run_id, prefix, root)?;
    let (guard, node) =
        join_domain("controller", &run_id.to_string(), &ipc).map_err(|e| e.to_string())?;
    let t = Topics::new(run_id);
    let link = IpcLink::open(
        node,
        (&t.inputs(), &t.inputs_event()),
        (&t.signals(), &t.signals_event()),
    )
    .map_err(|e| e.to_string())?;
    Ok(Box::new(HilLink {
        ends: Ends::Model { link, names },
        core: Core::from_env(),
        _domain: guard,
    }))
}

/// Hands a link opened by `open` to C: the link, or NULL with the reason in `err`.
fn opened(
    got: std::thread::Result<Result<Box<HilLink>, String>>,
    function: &str,
    err: *mut c_char,
    err_len: usize,
) -> *mut HilLink {
    match got {
        Ok(Ok(link)) => Box::into_raw(link),
        Ok(Err(msg)) => {
            write_str(err, err_len, &msg);
            std::ptr::null_mut()
        }
        Err(_) => {
            write_str(err, err_len, &format!("{function} panicked"));
            std::ptr::null_mut()
        }
    }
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
    let got = catch_unwind(|| open(run_id, iox2_prefix, iox2_root));
    opened(got, "hil_controller_open", err, err_len)
}

/// Joins the run `run_id` of a model (`hil run --fmu`) as its controller, in the domain
/// `iox2_prefix`, `iox2_root` as [`hil_controller_open`]: it takes the model's outputs on
/// `hil/<run>/signals` and answers with its inputs on `hil/<run>/inputs`. `outputs` and
/// `inputs` are the run's names, comma-separated, in message order (NULL: `HIL_MODEL_OUTPUTS`,
/// `HIL_MODEL_INPUTS`). NULL on failure (names not set, empty, repeated, more than 48; the
/// domain), with the message in `err`.
///
/// # Safety
/// As [`hil_controller_open`].
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hil_model_controller_open(
    run_id: *const c_char,
    iox2_prefix: *const c_char,
    iox2_root: *const c_char,
    outputs: *const c_char,
    inputs: *const c_char,
    err: *mut c_char,
    err_len: usize,
) -> *mut HilLink {
    let got = catch_unwind(|| open_model(run_id, iox2_prefix, iox2_root, outputs, inputs));
    opened(got, "hil_model_controller_open", err, err_len)
}

/// Why a Signals is not one of this run's to control on (the checks of `Signals::check`, the
/// layout's with both hashes).
fn check_signals(s: &Signals, names: &SignalNames) -> Result<(), String> {
    if s.layout != names.layout() {
        return Err(format!(
            "Signals of other names: layout {:#018x}, where this link's names (outputs {}; \
             inputs {}) hash to {:#018x}",
            s.layout,
            names.outputs().join(","),
            names.inputs().join(","),
            names.layout()
        ));
    }
    s.check(names.outputs().len(), names.layout())
        .map_err(|why| format!("Signals refused: {why}"))
}

impl Core {
    fn from_env() -> Self {
        let spin = std::env::var("HIL_WAIT").is_ok_and(|w| w == "spin");
        let sync = std::env::var("HIL_SYNC").unwrap_or_else(|_| "lockstep".into());
        Self {
            notify: !spin,
            spin,
            in_order: sync == "lockstep",
            free: sync == "free",
            session: new_session(),
            seq: 0,
            plant_session: 0,
            last_seq: None,
            rejected: 0,
            why_rejected: String::new(),
            error: CString::default(),
        }
    }

    fn fail_with(&mut self, code: i32, msg: String) -> i32 {
        self.error = CString::new(msg.replace('\0', " ")).unwrap_or_default();
        code
    }

    fn fail(&mut self, msg: String) -> i32 {
        self.fail_with(HIL_ERR_IPC, msg)
    }

    /// Whether `s` is a message to answer: valid, of the plant's session, newer than the last.
    /// One that `check` refuses is counted with its reason.
    fn admit<In: Taken>(&mut self, s: &In, check: &impl Fn(&In) -> Result<(), String>) -> bool {
        if s.flags() & flags::INVALID != 0 {
            return false;
        }
        if let Err(why) = check(s) {
            self.rejected += 1;
            self.why_rejected = why;
            return false;
        }
        if s.session() != self.plant_session {
            self.plant_session = s.session();
            self.last_seq = None;
        }
        if self.last_seq.is_some_and(|last| s.seq() <= last) {
            return false;
        }
        self.last_seq = Some(s.seq());
        true
    }

    fn wait<Out, In: Taken>(
        &mut self,
        link: &impl Link<Out, In>,
        check: impl Fn(&In) -> Result<(), String>,
        out: &mut In,
        timeout_ns: u64,
    ) -> i32 {
        let start = monotonic_ns();
        let deadline = start.saturating_add(timeout_ns);
        // A spinner does not wake the plant with each answer; a message that has not come by
        // then may be waiting for a plant asleep on the last answer's event: wake it once.
        let mut nudge_at = (self.spin && !self.free).then(|| start.saturating_add(NUDGE_AFTER_NS));
        loop {
            let mut got = false;
            loop {
                match link.receive() {
                    Ok(Some(s)) => {
                        if self.admit(&s, &check) {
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
                    if let Err(e) = link.wake_peer() {
                        return self.fail(e.to_string());
                    }
                }
                std::hint::spin_loop();
                continue;
            }
            let left = deadline - now;
            if self.free {
                std::thread::sleep(Duration::from_nanos(left.min(FREE_POLL_NS)));
            } else if let Err(e) = link.wait(Duration::from_nanos(left.min(10_000_000))) {
                return self.fail(e.to_string());
            }
        }
    }

    /// Publishes the answer `make(seq, session)` and wakes the plant: 0 or an error.
    fn send<Out, In>(
        &mut self,
        link: &impl Link<Out, In>,
        make: impl FnOnce(u64, u64) -> Out,
    ) -> i32 {
        if let Err(e) = link.send(make(self.seq, self.session)) {
            return self.fail(e.to_string());
        }
        if self.notify
            && let Err(e) = link.wake_peer()
        {
            return self.fail(e.to_string());
        }
        self.seq += 1;
        0
    }
}

/// What a quadrotor's function says of a model's link, and the reverse.
const NOT_A_MODEL: &str = "this link is the quadrotor's (hil_controller_open): a model's run is \
                           joined with hil_model_controller_open";
const A_MODEL: &str = "this link is a model's (hil_model_controller_open): it takes Signals \
                       (hil_wait_signals) and answers with hil_send_inputs";

impl HilLink {
    fn wait_state(&mut self, out: &mut State, timeout_ns: u64) -> i32 {
        match &self.ends {
            Ends::Quadrotor(link) => self.core.wait(
                link,
                |s| s.check().map_err(|why| format!("State refused: {why}")),
                out,
                timeout_ns,
            ),
            Ends::Model { .. } => self.core.fail_with(HIL_ERR_ARGUMENT, A_MODEL.into()),
        }
    }

    fn send_command(&mut self, s: &State, omega: [f64; 4], compute_ns: u64) -> i32 {
        let Ends::Quadrotor(link) = &self.ends else {
            return self.core.fail_with(HIL_ERR_ARGUMENT, A_MODEL.into());
        };
        self.core.send(link, |seq, session| RotorCommand {
            seq,
            session,
            sim_time: s.sim_time,
            publish_ns: monotonic_ns(),
            flags: 0,
            _reserved: 0,
            omega,
            state_seq: s.seq,
            state_session: s.session,
            state_publish_ns: s.publish_ns,
            compute_ns,
        })
    }

    fn wait_signals(&mut self, out: &mut Signals, timeout_ns: u64) -> i32 {
        match &self.ends {
            Ends::Model { link, names } => {
                self.core
                    .wait(link, |s| check_signals(s, names), out, timeout_ns)
            }
            Ends::Quadrotor(_) => self.core.fail_with(HIL_ERR_ARGUMENT, NOT_A_MODEL.into()),
        }
    }

    /// `inputs` is the caller's array of `count` doubles, not yet read.
    fn send_inputs(
        &mut self,
        s: &Signals,
        inputs: *const f64,
        count: usize,
        compute_ns: u64,
    ) -> i32 {
        let Ends::Model { link, names } = &self.ends else {
            return self.core.fail_with(HIL_ERR_ARGUMENT, NOT_A_MODEL.into());
        };
        let want = names.inputs();
        if count != want.len() {
            let msg = format!(
                "hil_send_inputs: {count} inputs given where the model has {} ({}): nothing \
                 was sent",
                want.len(),
                want.join(",")
            );
            return self.core.fail_with(HIL_ERR_ARGUMENT, msg);
        }
        let mut u = [0.0; MAX_SIGNALS];
        // Safety: the caller's array holds `count` doubles (hil.h), and count <= MAX_SIGNALS.
        unsafe { std::ptr::copy_nonoverlapping(inputs, u.as_mut_ptr(), count) };
        if let Some(i) = u[..count].iter().position(|v| !v.is_finite()) {
            let msg = format!(
                "hil_send_inputs: the input `{}` is {}, not a finite number: nothing was sent",
                want[i], u[i]
            );
            return self.core.fail_with(HIL_ERR_ARGUMENT, msg);
        }
        let layout = names.layout();
        self.core.send(link, |seq, session| {
            let mut a = Signals::empty(layout);
            a.seq = seq;
            a.session = session;
            a.step = s.step;
            a.sim_time = s.sim_time;
            a.set_values(&u[..count]);
            a.answer_seq = s.seq;
            a.answer_session = s.session;
            a.answer_publish_ns = s.publish_ns;
            a.compute_ns = compute_ns;
            a.publish_ns = monotonic_ns();
            a
        })
    }

    fn names(&self) -> Option<&SignalNames> {
        match &self.ends {
            Ends::Model { names, .. } => Some(names),
            Ends::Quadrotor(_) => None,
        }
    }
}

/// Waits up to `timeout_ns` for the next State to answer and copies it into `out`: 1 got one,
/// 0 timed out, < 0 an error ([`hil_last_error`]). With `HIL_SYNC=lockstep` (or unset) at open,
/// every State in order (a lockstep plant wants each requested one answered); with `free` or
/// `triggered`, the newest one waiting (newest-sample semantics). States that are invalid, not
/// finite, out of range, replayed or older than one already taken are skipped (the broken ones
/// counted, [`hil_rejected`]). Polls without sleeping when `HIL_WAIT=spin`, every 100 µs in
/// free mode (the plant wakes nobody then), else sleeps on the plant's event. A model's link:
/// `HIL_ERR_ARGUMENT`.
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
    catch_unwind(AssertUnwindSafe(|| l.send_command(s, w, compute_ns))).unwrap_or(HIL_ERR_PANIC)
}

/// A model's [`hil_wait_state`]: waits up to `timeout_ns` for the next Signals (the model's
/// outputs) to answer, into `out`: 1 got one, 0 timed out, < 0 an error. In order or the newest
/// as `HIL_SYNC` says, waiting as `HIL_WAIT` says. Signals of another layout (other names),
/// another count, with a value or a time that is not finite or a negative time are refused and
/// counted ([`hil_rejected`] tells how many and why); invalid, replayed or older ones skipped.
/// The quadrotor's link: `HIL_ERR_ARGUMENT`.
///
/// # Safety
/// `link` is from [`hil_model_controller_open`] and not closed; `out` points to a
/// `hil_signals`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hil_wait_signals(
    link: *mut HilLink,
    out: *mut Signals,
    timeout_ns: u64,
) -> i32 {
    if link.is_null() || out.is_null() {
        return HIL_ERR_ARGUMENT;
    }
    // Safety: both are valid and unaliased for the call (the caller's contract above).
    let (l, o) = unsafe { (&mut *link, &mut *out) };
    catch_unwind(AssertUnwindSafe(|| l.wait_signals(o, timeout_ns))).unwrap_or(HIL_ERR_PANIC)
}

/// Publishes the Signals answering `answered` with the model's inputs `inputs[0..count]` in
/// the run's order: `answer_seq`, `answer_session`, `answer_publish_ns` echo it, `step` and
/// `sim_time` are its, `layout` the link's, `compute_ns` given; then wakes the plant. 0 ok;
/// `HIL_ERR_ARGUMENT` (nothing sent, the reason in [`hil_last_error`]) if `count` is not the
/// run's number of inputs or an input is not finite; < 0 another error.
///
/// # Safety
/// `link` is open; `answered` points to a `hil_signals`, `inputs` to `count` doubles.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hil_send_inputs(
    link: *mut HilLink,
    answered: *const Signals,
    inputs: *const f64,
    count: usize,
    compute_ns: u64,
) -> i32 {
    if link.is_null() || answered.is_null() || (inputs.is_null() && count > 0) {
        return HIL_ERR_ARGUMENT;
    }
    // Safety: as documented above; `inputs` is read once `count` is known to be the run's.
    let (l, s) = unsafe { (&mut *link, &*answered) };
    let inputs = if inputs.is_null() {
        std::ptr::NonNull::dangling().as_ptr()
    } else {
        inputs
    };
    catch_unwind(AssertUnwindSafe(|| {
        l.send_inputs(s, inputs, count, compute_ns)
    }))
    .unwrap_or(HIL_ERR_PANIC)
}

/// The index of `name` in `names`, -1 if it is none of them.
fn index_of(names: Option<&[String]>, name: *const c_char) -> c_int {
    let Ok(Some(name)) = cstr(name, "name") else {
        return -1;
    };
    names
        .and_then(|n| n.iter().position(|n| n == name))
        .map_or(-1, |i| i as c_int)
}

/// The index of the model's output `name` in a `hil_signals`' `values`, -1 if the run has no
/// such output (or the link is the quadrotor's, or NULL).
///
/// # Safety
/// `link` is open or NULL; `name` is NUL-terminated or NULL.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hil_signal_index(link: *const HilLink, name: *const c_char) -> c_int {
    if link.is_null() {
        return -1;
    }
    // Safety: open link.
    let l = unsafe { &*link };
    catch_unwind(AssertUnwindSafe(|| {
        index_of(l.names().map(SignalNames::outputs), name)
    }))
    .unwrap_or(-1)
}

/// The index of the model's input `name` in the answer's inputs, -1 if the run has none.
///
/// # Safety
/// As [`hil_signal_index`].
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hil_input_index(link: *const HilLink, name: *const c_char) -> c_int {
    if link.is_null() {
        return -1;
    }
    // Safety: open link.
    let l = unsafe { &*link };
    catch_unwind(AssertUnwindSafe(|| {
        index_of(l.names().map(SignalNames::inputs), name)
    }))
    .unwrap_or(-1)
}

/// How many outputs the model's run has (the `count` of its Signals), -1 if the link is not a
/// model's.
///
/// # Safety
/// `link` is open or NULL.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hil_signal_count(link: *const HilLink) -> c_int {
    // Safety: open link or NULL.
    unsafe { link.as_ref() }
        .and_then(HilLink::names)
        .map_or(-1, |n| n.outputs().len() as c_int)
}

/// How many inputs the model's run has (what [`hil_send_inputs`] takes), -1 if the link is
/// not a model's.
///
/// # Safety
/// `link` is open or NULL.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hil_input_count(link: *const HilLink) -> c_int {
    // Safety: open link or NULL.
    unsafe { link.as_ref() }
        .and_then(HilLink::names)
        .map_or(-1, |n| n.inputs().len() as c_int)
}

/// How many received messages the link refused as broken since it opened (another layout or
/// count, not finite, out of range), and in `why` (`why_len` bytes, NUL-terminated; NULL: not
/// asked) the reason of the last one ("" if none). 0 for a NULL link.
///
/// # Safety
/// `link` is open or NULL; `why` has `why_len` writable bytes or is NULL.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hil_rejected(
    link: *const HilLink,
    why: *mut c_char,
    why_len: usize,
) -> u64 {
    // Safety: open link or NULL.
    let Some(l) = (unsafe { link.as_ref() }) else {
        write_str(why, why_len, "");
        return 0;
    };
    write_str(why, why_len, &l.core.why_rejected);
    l.core.rejected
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
    unsafe { (*link).core.error.as_ptr() }
}

/// CLOCK_MONOTONIC in ns: the clock of every process of the rig.
#[unsafe(no_mangle)]
pub extern "C" fn hil_now_ns() -> u64 {
    monotonic_ns()
}

/// Leaves the run and frees the link (NULL is ignored), of either kind.
///
/// # Safety
/// `link` is from [`hil_controller_open`] or [`hil_model_controller_open`] and not used after.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hil_close(link: *mut HilLink) {
    if !link.is_null() {
        // Safety: made by Box::into_raw in an open function, closed once.
        let b = unsafe { Box::from_raw(link) };
        let _ = catch_unwind(AssertUnwindSafe(move || drop(b)));
    }
}
