//! A fake Quanser `libhil.so`, for tests only: it exports the functions the Qube bridge uses, with
//! `hil.h`'s signatures, and puts the simulated hardware twin behind them. The "hardware" is a
//! separate process (`fake-qube-device`, next to this library), started at `hil_open`, so that the
//! watchdog still acts when the process using the library is SIGKILLed.
//!
//! One card per process. Fault injection through `FAKE_HIL_FAULT` (comma-separated):
//! - `open_failure` — `hil_open` fails with QERR_BOARD_NOT_FOUND;
//! - `board_already_open` — `hil_open` fails with QERR_BOARD_ALREADY_OPEN (a card left open by a
//!   killed process gives the same: the device keeps its lock file, `FAKE_HIL_LOCK`, until closed);
//! - `amplifier_fault_after=S` — digital input 0 (amplifier fault) rises S s after the amplifier is
//!   enabled;
//! - `missed_samples_after=S` — the task's buffer loses 3 samples once, at the first sample S s after
//!   the task started that falls in an episode (the bridge's LED green);
//! - `stop_reloading_after=S` — `hil_watchdog_reload` stops reaching the card S s after the
//!   watchdog started (a process that stops reloading), so the watchdog expires;
//! - `task_read_zero_after=N` — `hil_task_read` returns 0 (no sample read, as a task that stopped)
//!   from its (N+1)-th call on;
//! - `write_failure_after=N` — `hil_write` fails (nothing reaches the card) from its (N+1)-th call
//!   on; with `write_failures=K`, only K calls fail, then writes reach the card again;
//! - `reload_expired_after=N` — the watchdog expires at the (N+1)-th `hil_watchdog_reload` (the card
//!   sets 0 V and the amplifier LOW), which returns 0 (expired).
//!
//! The counts make these faults land at the same call however loaded the machine is.
//!
//! What the device does is written to `FAKE_HIL_STATE` (see the device's docs).
#![allow(unsafe_code)] // a C ABI library: the exported functions take raw pointers from the caller

use std::collections::VecDeque;
use std::ffi::{CStr, c_char, c_double, c_int, c_uint, c_void};
use std::io::{BufRead, BufReader, Write};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{Receiver, channel};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

type Handle = *mut c_void;

const QERR_OUT_OF_MEMORY: c_int = 1;
const QERR_INVALID_ARGUMENT: c_int = 4;
const QERR_BOARD_NOT_FOUND: c_int = 108;
const QERR_BUFFER_OVERFLOW: c_int = 111;
const QERR_BOARD_ALREADY_OPEN: c_int = 1073;
/// Any code the fake uses for "the device process is gone".
const QERR_DEVICE_GONE: c_int = 1203;
/// The fake's code for an injected write failure (`write_failure_after`).
const QERR_INJECTED_WRITE_FAILURE: c_int = 1204;

const CARD: Handle = 0x0c4d as Handle;
const TASK: Handle = 0x7a5c as Handle;

struct Sample {
    encoders: [i32; 2],
    tach: f64,
    current: f64,
    digital: [bool; 3],
}

#[derive(Default)]
struct TaskBuffer {
    samples: VecDeque<Sample>,
    capacity: usize,
    overflows: u64,
    device_overflows: u64,
    expired: bool,
    gone: bool,
}

struct Fake {
    child: Child,
    stdin: ChildStdin,
    replies: Receiver<String>,
    buffer: Arc<(Mutex<TaskBuffer>, Condvar)>,
    watchdog_started: Option<Instant>,
    stop_reloading_after: Option<f64>,
    reloads_stopped_logged: bool,
    /// Calls so far, for the counted faults.
    task_reads: u64,
    writes: u64,
    reloads: u64,
}

static FAKE: Mutex<Option<Fake>> = Mutex::new(None);

fn faults() -> String {
    std::env::var("FAKE_HIL_FAULT").unwrap_or_default()
}

fn fault(name: &str) -> bool {
    faults().split(',').any(|f| f.trim() == name)
}

fn fault_value(name: &str) -> Option<f64> {
    faults().split(',').find_map(|f| f.trim().strip_prefix(&format!("{name}=")).and_then(|v| v.parse().ok()))
}

fn send(fake: &mut Fake, line: &str) -> c_int {
    if writeln!(fake.stdin, "{line}").and_then(|()| fake.stdin.flush()).is_err() { -QERR_DEVICE_GONE } else { 0 }
}

fn with_fake(f: impl FnOnce(&mut Fake) -> c_int) -> c_int {
    let mut guard = FAKE.lock().unwrap_or_else(|p| p.into_inner());
    match guard.as_mut() {
        Some(fake) => f(fake),
        None => -QERR_INVALID_ARGUMENT,
    }
}

/// The device binary: next to this library (cargo puts both in target/<profile>/), or FAKE_HIL_DEVICE.
fn device_path() -> std::path::PathBuf {
    if let Some(p) = std::env::var_os("FAKE_HIL_DEVICE") {
        return p.into();
    }
    let mut info: libc_dl::DlInfo = libc_dl::DlInfo::default();
    // SAFETY: dladdr only reads the address of one of our own functions and fills `info`.
    let found = unsafe { libc_dl::dladdr(hil_open as *const c_void, &mut info) } != 0;
    if found && !info.dli_fname.is_null() {
        // SAFETY: dladdr's dli_fname is a NUL-terminated path valid while the library is loaded.
        let lib = unsafe { CStr::from_ptr(info.dli_fname) }.to_string_lossy().into_owned();
        if let Some(dir) = std::path::Path::new(&lib).parent() {
            return dir.join("fake-qube-device");
        }
    }
    "fake-qube-device".into()
}

/// dladdr(3), to find this library's own directory, without a libc crate.
mod libc_dl {
    use std::ffi::{c_char, c_int, c_void};
    #[repr(C)]
    pub struct DlInfo {
        pub dli_fname: *const c_char,
        pub dli_fbase: *mut c_void,
        pub dli_sname: *const c_char,
        pub dli_saddr: *mut c_void,
    }
    impl Default for DlInfo {
        fn default() -> Self {
            Self {
                dli_fname: std::ptr::null(),
                dli_fbase: std::ptr::null_mut(),
                dli_sname: std::ptr::null(),
                dli_saddr: std::ptr::null_mut(),
            }
        }
    }
    unsafe extern "C" {
        pub fn dladdr(addr: *const c_void, info: *mut DlInfo) -> c_int;
    }
}

/// `t_error hil_open(const char * card_type, const char * card_identifier, t_card * card)`
///
/// # Safety
/// As hil.h: NUL-terminated strings and a valid out-pointer.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hil_open(card_type: *const c_char, card_identifier: *const c_char, card: *mut Handle) -> c_int {
    if card_type.is_null() || card_identifier.is_null() || card.is_null() {
        return -QERR_INVALID_ARGUMENT;
    }
    // SAFETY: the caller passes NUL-terminated strings (hil.h's contract).
    let kind = unsafe { CStr::from_ptr(card_type) }.to_string_lossy().into_owned();
    if kind != "qube_servo2_usb" || fault("open_failure") {
        return -QERR_BOARD_NOT_FOUND;
    }
    if fault("board_already_open") {
        return -QERR_BOARD_ALREADY_OPEN;
    }
    let mut guard = FAKE.lock().unwrap_or_else(|p| p.into_inner());
    if guard.is_some() {
        return -QERR_BOARD_ALREADY_OPEN;
    }
    // Its own process group: signals meant for the bridge's group (a launcher's SIGTERM, Ctrl-C)
    // must not reach the "hardware".
    let mut command = Command::new(device_path());
    std::os::unix::process::CommandExt::process_group(&mut command, 0);
    let Ok(mut child) = command.stdin(Stdio::piped()).stdout(Stdio::piped()).stderr(Stdio::inherit()).spawn() else {
        return -QERR_BOARD_NOT_FOUND;
    };
    let (Some(stdin), Some(stdout)) = (child.stdin.take(), child.stdout.take()) else { return -QERR_OUT_OF_MEMORY };
    let (tx, replies) = channel();
    let buffer: Arc<(Mutex<TaskBuffer>, Condvar)> = Arc::default();
    let buf = buffer.clone();
    std::thread::spawn(move || {
        // The samples reach the task's buffer as a card's driver puts them there: not behind the PC's other work.
        furuta_runtime::ticker::raise_priority();
        let reader = BufReader::new(stdout);
        for line in reader.lines() {
            let Ok(line) = line else { break };
            let f: Vec<&str> = line.split_whitespace().collect();
            match f.first() {
                Some(&"s") if f.len() == 11 => {
                    let p = |i: usize| f[i].parse::<f64>().unwrap_or(0.0);
                    let sample = Sample {
                        encoders: [p(2) as i32, p(3) as i32],
                        tach: p(4),
                        current: p(5),
                        digital: [f[6] == "1", f[7] == "1", f[8] == "1"],
                    };
                    let (lock, cv) = &*buf;
                    let mut b = lock.lock().unwrap_or_else(|p| p.into_inner());
                    let device_overflows = p(9) as u64;
                    // Samples the device says were lost count as overflows of this buffer.
                    b.overflows += device_overflows.saturating_sub(b.device_overflows);
                    b.device_overflows = device_overflows;
                    b.expired = f[10] == "1";
                    if b.capacity > 0 && b.samples.len() >= b.capacity {
                        b.samples.pop_front(); // BUFFER_MODE_OVERWRITE_ON_OVERFLOW
                        b.overflows += 1;
                    }
                    b.samples.push_back(sample);
                    cv.notify_all();
                }
                Some(&"x") => {
                    let (lock, cv) = &*buf;
                    lock.lock().unwrap_or_else(|p| p.into_inner()).expired = true;
                    cv.notify_all();
                }
                _ => {
                    if tx.send(line).is_err() {
                        break;
                    }
                }
            }
        }
        let (lock, cv) = &*buf;
        lock.lock().unwrap_or_else(|p| p.into_inner()).gone = true;
        cv.notify_all();
    });
    let mut fake = Fake {
        child,
        stdin,
        replies,
        buffer,
        watchdog_started: None,
        stop_reloading_after: fault_value("stop_reloading_after"),
        reloads_stopped_logged: false,
        task_reads: 0,
        writes: 0,
        reloads: 0,
    };
    if send(&mut fake, "open") < 0 {
        return -QERR_BOARD_NOT_FOUND;
    }
    match fake.replies.recv_timeout(Duration::from_secs(5)).as_deref() {
        Ok("ok") => {}
        Ok("err 1073") => {
            let _ = fake.child.wait();
            return -QERR_BOARD_ALREADY_OPEN;
        }
        _ => {
            let _ = fake.child.kill();
            let _ = fake.child.wait();
            return -QERR_BOARD_NOT_FOUND;
        }
    }
    *guard = Some(fake);
    // SAFETY: `card` is a valid out-pointer (checked non-null above).
    unsafe { *card = CARD };
    0
}

/// `t_boolean hil_is_valid(t_card card)`
#[unsafe(no_mangle)]
pub extern "C" fn hil_is_valid(card: Handle) -> c_char {
    c_char::from(card == CARD && FAKE.lock().map(|g| g.is_some()).unwrap_or(false))
}

/// `t_error hil_close(t_card card)`
#[unsafe(no_mangle)]
pub extern "C" fn hil_close(card: Handle) -> c_int {
    if card != CARD {
        return -QERR_INVALID_ARGUMENT;
    }
    let mut guard = FAKE.lock().unwrap_or_else(|p| p.into_inner());
    let Some(mut fake) = guard.take() else { return -QERR_INVALID_ARGUMENT };
    let _ = send(&mut fake, "close");
    let _ = fake.child.wait();
    0
}

/// `t_error hil_set_encoder_counts(t_card card, const t_uint32 encoder_channels[], t_uint32 num_channels, const t_int32 buffer[])`
///
/// # Safety
/// As hil.h: arrays of `num_channels` elements.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hil_set_encoder_counts(
    card: Handle,
    channels: *const c_uint,
    num_channels: c_uint,
    buffer: *const c_int,
) -> c_int {
    if card != CARD || channels.is_null() || buffer.is_null() {
        return -QERR_INVALID_ARGUMENT;
    }
    // SAFETY: the caller passes arrays of num_channels elements.
    let (ch, v) =
        unsafe { (std::slice::from_raw_parts(channels, num_channels as usize), std::slice::from_raw_parts(buffer, num_channels as usize)) };
    let mut counts = [0i32; 2];
    for (c, value) in ch.iter().zip(v) {
        if let Some(slot) = counts.get_mut(*c as usize) {
            *slot = *value;
        }
    }
    with_fake(|f| send(f, &format!("enc {} {}", counts[0], counts[1])))
}

/// The fake supports one set of outputs: analog 0, digital 0, other 11000–11002.
fn outputs(analog: &[(u32, f64)], digital: &[(u32, bool)], other: &[(u32, f64)], f: &mut Fake) -> c_int {
    let volts = analog.iter().find(|(c, _)| *c == 0).map(|(_, v)| *v);
    let enable = digital.iter().find(|(c, _)| *c == 0).map(|(_, v)| *v);
    let led = |ch: u32| other.iter().find(|(c, _)| *c == ch).map(|(_, v)| *v);
    // Unchanged outputs keep their values: remember the last written ones.
    static LAST: Mutex<(f64, bool, [f64; 3])> = Mutex::new((0.0, false, [0.0; 3]));
    let mut last = LAST.lock().unwrap_or_else(|p| p.into_inner());
    if let Some(v) = volts {
        last.0 = v.clamp(-15.0, 15.0);
    }
    if let Some(e) = enable {
        last.1 = e;
    }
    for (i, ch) in [11000, 11001, 11002].into_iter().enumerate() {
        if let Some(v) = led(ch) {
            last.2[i] = v;
        }
    }
    send(f, &format!("w {} {} {} {} {}", last.0, u8::from(last.1), last.2[0], last.2[1], last.2[2]))
}

/// `t_error hil_write(t_card card, analog, pwm, digital, other channels and buffers)`
///
/// # Safety
/// As hil.h: each channel array and its buffer hold the given number of elements (NULL when 0).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hil_write(
    card: Handle,
    analog_channels: *const c_uint,
    num_analog_channels: c_uint,
    _pwm_channels: *const c_uint,
    _num_pwm_channels: c_uint,
    digital_lines: *const c_uint,
    num_digital_lines: c_uint,
    other_channels: *const c_uint,
    num_other_channels: c_uint,
    analog_buffer: *const c_double,
    _pwm_buffer: *const c_double,
    digital_buffer: *const c_char,
    other_buffer: *const c_double,
) -> c_int {
    if card != CARD {
        return -QERR_INVALID_ARGUMENT;
    }
    // SAFETY: the caller's arrays have the lengths it passes (hil.h's contract).
    let pairs = |ch: *const c_uint, v: *const c_double, n: c_uint| -> Vec<(u32, f64)> {
        if n == 0 || ch.is_null() || v.is_null() {
            return vec![];
        }
        // SAFETY: as above.
        let (c, v) = unsafe { (std::slice::from_raw_parts(ch, n as usize), std::slice::from_raw_parts(v, n as usize)) };
        c.iter().copied().zip(v.iter().copied()).collect()
    };
    let analog = pairs(analog_channels, analog_buffer, num_analog_channels);
    let other = pairs(other_channels, other_buffer, num_other_channels);
    let digital: Vec<(u32, bool)> = if num_digital_lines == 0 || digital_lines.is_null() || digital_buffer.is_null() {
        vec![]
    } else {
        // SAFETY: as above.
        let (c, v) = unsafe {
            (
                std::slice::from_raw_parts(digital_lines, num_digital_lines as usize),
                std::slice::from_raw_parts(digital_buffer, num_digital_lines as usize),
            )
        };
        c.iter().copied().zip(v.iter().map(|b| *b != 0)).collect()
    };
    with_fake(|f| {
        f.writes += 1;
        // The (N+1)-th write on fails, K of them if `write_failures=K` says so.
        if let Some(after) = fault_value("write_failure_after")
            && f.writes as f64 > after
            && fault_value("write_failures").is_none_or(|k| (f.writes as f64) <= after + k)
        {
            eprintln!("fake libhil: fault write_failure: hil_write call {} fails", f.writes);
            return -QERR_INJECTED_WRITE_FAILURE;
        }
        outputs(&analog, &digital, &other, f)
    })
}

/// `t_error hil_read(t_card card, analog, encoder, digital, other channels and buffers)`
///
/// # Safety
/// As hil.h: each channel array and its buffer hold the given number of elements (NULL when 0).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hil_read(
    card: Handle,
    _analog_channels: *const c_uint,
    num_analog_channels: c_uint,
    encoder_channels: *const c_uint,
    num_encoder_channels: c_uint,
    digital_lines: *const c_uint,
    num_digital_lines: c_uint,
    other_channels: *const c_uint,
    num_other_channels: c_uint,
    analog_buffer: *mut c_double,
    encoder_buffer: *mut c_int,
    digital_buffer: *mut c_char,
    other_buffer: *mut c_double,
) -> c_int {
    if card != CARD {
        return -QERR_INVALID_ARGUMENT;
    }
    let reply = {
        let mut guard = FAKE.lock().unwrap_or_else(|p| p.into_inner());
        let Some(fake) = guard.as_mut() else { return -QERR_INVALID_ARGUMENT };
        if send(fake, "q") < 0 {
            return -QERR_DEVICE_GONE;
        }
        match fake.replies.recv_timeout(Duration::from_secs(2)) {
            Ok(r) => r,
            Err(_) => return -QERR_DEVICE_GONE,
        }
    };
    let f: Vec<f64> = reply.split_whitespace().skip(1).map(|w| w.parse().unwrap_or(0.0)).collect();
    if f.len() < 7 {
        return -QERR_DEVICE_GONE;
    }
    let sample =
        Sample { encoders: [f[0] as i32, f[1] as i32], tach: f[2], current: f[3], digital: [f[4] != 0.0, f[5] != 0.0, f[6] != 0.0] };
    // SAFETY: the caller's buffers hold one value per channel it asked for.
    unsafe {
        fill(
            &sample,
            (num_analog_channels, analog_buffer),
            (encoder_channels, num_encoder_channels, encoder_buffer),
            (digital_lines, num_digital_lines, digital_buffer),
            (other_channels, num_other_channels, other_buffer),
        )
    };
    0
}

/// Copy one sample into the caller's buffers, by channel.
///
/// # Safety
/// Each buffer holds `n` elements and each channel array `n` channels.
unsafe fn fill(
    s: &Sample,
    (na, ab): (c_uint, *mut c_double),
    (ec, ne, eb): (*const c_uint, c_uint, *mut c_int),
    (dc, nd, db): (*const c_uint, c_uint, *mut c_char),
    (oc, no, ob): (*const c_uint, c_uint, *mut c_double),
) {
    // SAFETY (whole body): the caller's contract above.
    unsafe {
        for i in 0..na as usize {
            *ab.add(i) = s.current;
        }
        for i in 0..ne as usize {
            *eb.add(i) = s.encoders.get(*ec.add(i) as usize).copied().unwrap_or(0);
        }
        for i in 0..nd as usize {
            *db.add(i) = c_char::from(s.digital.get(*dc.add(i) as usize).copied().unwrap_or(false));
        }
        for i in 0..no as usize {
            *ob.add(i) = if *oc.add(i) == 14000 { s.tach } else { 0.0 };
        }
    }
}

struct TaskChannels {
    analog: c_uint,
    encoders: Vec<c_uint>,
    digital: Vec<c_uint>,
    other: Vec<c_uint>,
}
static TASK_CHANNELS: Mutex<Option<TaskChannels>> = Mutex::new(None);

/// `t_error hil_task_create_reader(t_card card, t_uint32 samples_in_buffer, analog, encoder, digital, other channels, t_task *task)`
///
/// # Safety
/// As hil.h: channel arrays of the given lengths (NULL when 0), a valid out-pointer.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hil_task_create_reader(
    card: Handle,
    samples_in_buffer: c_uint,
    _analog_channels: *const c_uint,
    num_analog_channels: c_uint,
    encoder_channels: *const c_uint,
    num_encoder_channels: c_uint,
    digital_lines: *const c_uint,
    num_digital_lines: c_uint,
    other_channels: *const c_uint,
    num_other_channels: c_uint,
    task: *mut Handle,
) -> c_int {
    if card != CARD || task.is_null() || samples_in_buffer == 0 {
        return -QERR_INVALID_ARGUMENT;
    }
    let copy = |p: *const c_uint, n: c_uint| -> Vec<c_uint> {
        if n == 0 || p.is_null() {
            vec![]
        } else {
            // SAFETY: the caller's arrays have the lengths it passes.
            unsafe { std::slice::from_raw_parts(p, n as usize) }.to_vec()
        }
    };
    *TASK_CHANNELS.lock().unwrap_or_else(|p| p.into_inner()) = Some(TaskChannels {
        analog: num_analog_channels,
        encoders: copy(encoder_channels, num_encoder_channels),
        digital: copy(digital_lines, num_digital_lines),
        other: copy(other_channels, num_other_channels),
    });
    let r = with_fake(|f| {
        f.buffer.0.lock().unwrap_or_else(|p| p.into_inner()).capacity = samples_in_buffer as usize;
        0
    });
    if r == 0 {
        // SAFETY: a valid out-pointer (checked non-null).
        unsafe { *task = TASK };
    }
    r
}

/// `t_error hil_task_set_buffer_overflow_mode(t_task task, t_buffer_overflow_mode mode)`: the fake
/// always overwrites (mode 1) and counts overflows.
#[unsafe(no_mangle)]
pub extern "C" fn hil_task_set_buffer_overflow_mode(task: Handle, mode: c_int) -> c_int {
    if task != TASK || !(0..=4).contains(&mode) { -QERR_INVALID_ARGUMENT } else { 0 }
}

/// `t_int hil_task_get_buffer_overflows(t_task task)`
#[unsafe(no_mangle)]
pub extern "C" fn hil_task_get_buffer_overflows(task: Handle) -> c_int {
    if task != TASK {
        return -QERR_INVALID_ARGUMENT;
    }
    with_fake(|f| f.buffer.0.lock().unwrap_or_else(|p| p.into_inner()).overflows as c_int)
}

/// `t_error hil_task_start(t_task task, t_clock clock, t_double frequency, t_uint32 num_samples)`
#[unsafe(no_mangle)]
pub extern "C" fn hil_task_start(task: Handle, clock: c_int, frequency: c_double, _num_samples: c_uint) -> c_int {
    if task != TASK || clock != 0 || frequency.is_nan() || frequency <= 0.0 {
        return -QERR_INVALID_ARGUMENT;
    }
    with_fake(|f| send(f, &format!("start {frequency}")))
}

/// `t_error hil_task_read(t_task task, t_uint32 num_samples, analog, encoder, digital, other buffers)`:
/// blocks until `num_samples` samples of the task's clock are in; returns that number.
///
/// # Safety
/// As hil.h: each buffer holds num_samples × its channel count values (NULL when the task has none).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hil_task_read(
    task: Handle,
    num_samples: c_uint,
    analog_buffer: *mut c_double,
    encoder_buffer: *mut c_int,
    digital_buffer: *mut c_char,
    other_buffer: *mut c_double,
) -> c_int {
    if task != TASK {
        return -QERR_INVALID_ARGUMENT;
    }
    let buffer = {
        let mut guard = FAKE.lock().unwrap_or_else(|p| p.into_inner());
        let Some(fake) = guard.as_mut() else { return -QERR_INVALID_ARGUMENT };
        fake.task_reads += 1;
        if fault_value("task_read_zero_after").is_some_and(|after| fake.task_reads as f64 > after) {
            return 0; // no sample read: the buffers are left as they were
        }
        fake.buffer.clone()
    };
    let channels = TASK_CHANNELS.lock().unwrap_or_else(|p| p.into_inner());
    let Some(ch) = channels.as_ref() else { return -QERR_INVALID_ARGUMENT };
    let (lock, cv) = &*buffer;
    for n in 0..num_samples as usize {
        let mut b = lock.lock().unwrap_or_else(|p| p.into_inner());
        let deadline = Instant::now() + Duration::from_secs(1);
        while b.samples.is_empty() {
            if b.gone || Instant::now() > deadline {
                return -QERR_DEVICE_GONE;
            }
            b = cv.wait_timeout(b, Duration::from_millis(100)).unwrap_or_else(|p| p.into_inner()).0;
        }
        let s = b.samples.pop_front().expect("not empty");
        drop(b);
        // SAFETY: the caller's buffers hold num_samples samples of each channel kind.
        unsafe {
            fill(
                &s,
                (ch.analog, if analog_buffer.is_null() { analog_buffer } else { analog_buffer.add(n * ch.analog as usize) }),
                (
                    ch.encoders.as_ptr(),
                    ch.encoders.len() as c_uint,
                    if encoder_buffer.is_null() { encoder_buffer } else { encoder_buffer.add(n * ch.encoders.len()) },
                ),
                (
                    ch.digital.as_ptr(),
                    ch.digital.len() as c_uint,
                    if digital_buffer.is_null() { digital_buffer } else { digital_buffer.add(n * ch.digital.len()) },
                ),
                (
                    ch.other.as_ptr(),
                    ch.other.len() as c_uint,
                    if other_buffer.is_null() { other_buffer } else { other_buffer.add(n * ch.other.len()) },
                ),
            )
        };
    }
    num_samples as c_int
}

/// `t_error hil_task_stop(t_task task)`
#[unsafe(no_mangle)]
pub extern "C" fn hil_task_stop(task: Handle) -> c_int {
    if task != TASK {
        return -QERR_INVALID_ARGUMENT;
    }
    with_fake(|f| send(f, "stop"))
}

/// `t_error hil_task_delete(t_task task)`
#[unsafe(no_mangle)]
pub extern "C" fn hil_task_delete(task: Handle) -> c_int {
    if task != TASK {
        return -QERR_INVALID_ARGUMENT;
    }
    *TASK_CHANNELS.lock().unwrap_or_else(|p| p.into_inner()) = None;
    with_fake(|f| send(f, "delete"))
}

/// `t_error hil_watchdog_set_analog_expiration_state(t_card card, const t_uint channels[], t_uint num_channels, const t_double voltages[])`
///
/// # Safety
/// As hil.h: arrays of num_channels elements.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hil_watchdog_set_analog_expiration_state(
    card: Handle,
    channels: *const c_uint,
    num_channels: c_uint,
    voltages: *const c_double,
) -> c_int {
    if card != CARD || num_channels == 0 || channels.is_null() || voltages.is_null() {
        return -QERR_INVALID_ARGUMENT;
    }
    // SAFETY: as the contract says.
    let (c, v) = unsafe { (*channels, *voltages) };
    if c != 0 || v != 0.0 {
        return -QERR_INVALID_ARGUMENT; // the fake expires to 0 V on analog 0 only
    }
    with_fake(|f| send(f, &format!("wd_exp {v} pending")))
}

/// `t_error hil_watchdog_set_digital_expiration_state(t_card card, const t_uint channels[], t_uint num_channels, const t_digital_state states[])`
///
/// # Safety
/// As hil.h: arrays of num_channels elements.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hil_watchdog_set_digital_expiration_state(
    card: Handle,
    channels: *const c_uint,
    num_channels: c_uint,
    states: *const c_int,
) -> c_int {
    if card != CARD || num_channels == 0 || channels.is_null() || states.is_null() {
        return -QERR_INVALID_ARGUMENT;
    }
    // SAFETY: as the contract says.
    let (c, s) = unsafe { (*channels, *states) };
    if c != 0 || s != 0 {
        return -QERR_INVALID_ARGUMENT; // the fake expires to LOW on digital 0 only
    }
    with_fake(|f| send(f, "wd_exp 0 low"))
}

/// `t_error hil_watchdog_start(t_card card, t_double timeout)`
#[unsafe(no_mangle)]
pub extern "C" fn hil_watchdog_start(card: Handle, timeout: c_double) -> c_int {
    if card != CARD || timeout.is_nan() || timeout <= 0.0 {
        return -QERR_INVALID_ARGUMENT;
    }
    with_fake(|f| {
        f.watchdog_started = Some(Instant::now());
        send(f, &format!("wd_start {timeout}"))
    })
}

/// `t_error hil_watchdog_reload(t_card card)`: 1 if reloaded in time, 0 if it had expired.
#[unsafe(no_mangle)]
pub extern "C" fn hil_watchdog_reload(card: Handle) -> c_int {
    if card != CARD {
        return -QERR_INVALID_ARGUMENT;
    }
    with_fake(|f| {
        f.reloads += 1;
        if fault_value("reload_expired_after").is_some_and(|after| f.reloads as f64 > after) {
            let mut b = f.buffer.0.lock().unwrap_or_else(|p| p.into_inner());
            if !b.expired {
                b.expired = true;
                drop(b);
                let _ = send(f, "wd_expire");
            }
            return 0;
        }
        if f.buffer.0.lock().unwrap_or_else(|p| p.into_inner()).expired {
            return 0;
        }
        let stopped = matches!((f.stop_reloading_after, f.watchdog_started), (Some(after), Some(t)) if t.elapsed().as_secs_f64() >= after);
        if stopped {
            if !f.reloads_stopped_logged {
                f.reloads_stopped_logged = true;
                eprintln!("fake libhil: fault stop_reloading: reloads no longer reach the card");
            }
            return 1; // the process believes it reloaded
        }
        if send(f, "r") < 0 { -QERR_DEVICE_GONE } else { 1 }
    })
}

/// `t_error hil_watchdog_is_expired(t_card card)`
#[unsafe(no_mangle)]
pub extern "C" fn hil_watchdog_is_expired(card: Handle) -> c_int {
    if card != CARD {
        return -QERR_INVALID_ARGUMENT;
    }
    with_fake(|f| c_int::from(f.buffer.0.lock().unwrap_or_else(|p| p.into_inner()).expired))
}

/// `t_error hil_watchdog_stop(t_card card)`
#[unsafe(no_mangle)]
pub extern "C" fn hil_watchdog_stop(card: Handle) -> c_int {
    if card != CARD {
        return -QERR_INVALID_ARGUMENT;
    }
    with_fake(|f| {
        f.watchdog_started = None;
        send(f, "wd_stop")
    })
}

/// `t_error hil_watchdog_clear(t_card card)`
#[unsafe(no_mangle)]
pub extern "C" fn hil_watchdog_clear(card: Handle) -> c_int {
    if card != CARD {
        return -QERR_INVALID_ARGUMENT;
    }
    with_fake(|f| {
        f.buffer.0.lock().unwrap_or_else(|p| p.into_inner()).expired = false;
        send(f, "wd_clear")
    })
}

/// `t_error msg_get_error_messageA(const char * locale, t_error error_code, char * buffer, size_t length)`
///
/// # Safety
/// As quanser_messages.h: `buffer` is writable for `length` chars.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn msg_get_error_messageA(_locale: *const c_char, error_code: c_int, buffer: *mut c_char, length: usize) -> c_int {
    if buffer.is_null() || length == 0 {
        return -QERR_INVALID_ARGUMENT;
    }
    let text = match -error_code.abs() {
        c if c == -QERR_BOARD_ALREADY_OPEN => "The HIL board is already opened by another process (fake libhil).",
        c if c == -QERR_BOARD_NOT_FOUND => "The board could not be found: not connected, or its driver is not installed (fake libhil).",
        c if c == -QERR_BUFFER_OVERFLOW => "The task's buffer overflowed: samples were read slower than the clock (fake libhil).",
        c if c == -QERR_INVALID_ARGUMENT => "An invalid argument was passed (fake libhil).",
        c if c == -QERR_DEVICE_GONE => "The fake Qube device process is gone (fake libhil).",
        c if c == -QERR_INJECTED_WRITE_FAILURE => "The write did not reach the card (fake libhil, injected fault write_failure_after).",
        _ => "Unknown error (fake libhil).",
    };
    let bytes = text.as_bytes();
    let n = bytes.len().min(length - 1);
    // SAFETY: `buffer` is writable for `length` > n chars.
    unsafe {
        std::ptr::copy_nonoverlapping(bytes.as_ptr().cast::<c_char>(), buffer, n);
        *buffer.add(n) = 0;
    }
    0
}
