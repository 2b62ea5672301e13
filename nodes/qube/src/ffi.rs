//! The Quanser HIL SDK, loaded at run time. This module is the only place of the workspace with
//! `unsafe` code: the C functions of `hil.h` / `quanser_messages.h` are resolved by name from
//! `libhil.so` (nothing Quanser is linked, so the project builds and tests without the SDK) and
//! wrapped in a safe [`Card`] API that owns the card and its one task.
//!
//! The function types below are `hil.h`'s declarations on Linux, where `t_error`, `t_int`, `t_uint`,
//! `t_int32`, `t_uint32` and the enums (`t_clock`, `t_buffer_overflow_mode`, `t_digital_state`) are
//! 4-byte ints, `t_boolean` is a `char`, `t_double` a `double`, and `t_card` / `t_task` opaque
//! pointers. Errors are negative `QERR_*` codes; their text comes from `msg_get_error_messageA`.
#![allow(unsafe_code)] // the FFI boundary to libhil.so; each block says why it is sound

use std::ffi::{CString, c_char, c_double, c_int, c_uint, c_void};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use libloading::Library;

/// `t_card`, `t_task`: opaque handles.
type Handle = *mut c_void;
type TError = c_int;

/// `QERR_BOARD_ALREADY_OPEN`: a card opened by another process, or left open by a killed one.
pub const QERR_BOARD_ALREADY_OPEN: i32 = 1073;
/// `QERR_BOARD_NOT_FOUND`.
pub const QERR_BOARD_NOT_FOUND: i32 = 108;
/// `QERR_BUFFER_OVERFLOW`: the task's buffer overflowed (the reader fell behind the clock).
pub const QERR_BUFFER_OVERFLOW: i32 = 111;

/// `t_clock` HARDWARE_CLOCK_0.
pub const HARDWARE_CLOCK_0: c_int = 0;
/// `t_buffer_overflow_mode` BUFFER_MODE_OVERWRITE_ON_OVERFLOW: old samples are dropped and counted
/// (`hil_task_get_buffer_overflows`) instead of the task failing.
pub const BUFFER_MODE_OVERWRITE_ON_OVERFLOW: c_int = 1;
/// `t_digital_state` DIGITAL_STATE_LOW.
pub const DIGITAL_STATE_LOW: c_int = 0;

// hil.h
type HilOpen = unsafe extern "C" fn(card_type: *const c_char, card_identifier: *const c_char, card: *mut Handle) -> TError;
type HilClose = unsafe extern "C" fn(card: Handle) -> TError;
type HilSetEncoderCounts =
    unsafe extern "C" fn(card: Handle, channels: *const c_uint, num_channels: c_uint, buffer: *const c_int) -> TError;
type HilRead = unsafe extern "C" fn(
    card: Handle,
    analog_channels: *const c_uint,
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
) -> TError;
type HilWrite = unsafe extern "C" fn(
    card: Handle,
    analog_channels: *const c_uint,
    num_analog_channels: c_uint,
    pwm_channels: *const c_uint,
    num_pwm_channels: c_uint,
    digital_lines: *const c_uint,
    num_digital_lines: c_uint,
    other_channels: *const c_uint,
    num_other_channels: c_uint,
    analog_buffer: *const c_double,
    pwm_buffer: *const c_double,
    digital_buffer: *const c_char,
    other_buffer: *const c_double,
) -> TError;
type HilTaskCreateReader = unsafe extern "C" fn(
    card: Handle,
    samples_in_buffer: c_uint,
    analog_channels: *const c_uint,
    num_analog_channels: c_uint,
    encoder_channels: *const c_uint,
    num_encoder_channels: c_uint,
    digital_lines: *const c_uint,
    num_digital_lines: c_uint,
    other_channels: *const c_uint,
    num_other_channels: c_uint,
    task: *mut Handle,
) -> TError;
type HilTaskSetBufferOverflowMode = unsafe extern "C" fn(task: Handle, mode: c_int) -> TError;
type HilTaskGetBufferOverflows = unsafe extern "C" fn(task: Handle) -> c_int;
type HilTaskStart = unsafe extern "C" fn(task: Handle, clock: c_int, frequency: c_double, num_samples: c_uint) -> TError;
type HilTaskRead = unsafe extern "C" fn(
    task: Handle,
    num_samples: c_uint,
    analog_buffer: *mut c_double,
    encoder_buffer: *mut c_int,
    digital_buffer: *mut c_char,
    other_buffer: *mut c_double,
) -> TError;
type HilTaskOp = unsafe extern "C" fn(task: Handle) -> TError;
type HilWatchdogSetAnalog =
    unsafe extern "C" fn(card: Handle, channels: *const c_uint, num_channels: c_uint, voltages: *const c_double) -> TError;
type HilWatchdogSetDigital =
    unsafe extern "C" fn(card: Handle, channels: *const c_uint, num_channels: c_uint, states: *const c_int) -> TError;
type HilWatchdogStart = unsafe extern "C" fn(card: Handle, timeout: c_double) -> TError;
type HilCardOp = unsafe extern "C" fn(card: Handle) -> TError;
// quanser_messages.h
type MsgGetErrorMessageA = unsafe extern "C" fn(locale: *const c_char, error_code: TError, buffer: *mut c_char, length: usize) -> TError;

/// Where the SDK installs `libhil.so` (its examples link `-lhil` from the default paths), tried in
/// order after `hil_library` and `QUANSER_HIL_LIBRARY`; the bare name last (the loader's own search).
pub const SDK_LOCATIONS: &[&str] = &[
    "/usr/lib/x86_64-linux-gnu/libhil.so",
    "/usr/lib/aarch64-linux-gnu/libhil.so",
    "/usr/lib/libhil.so",
    "/usr/local/lib/libhil.so",
    "/opt/quanser/hil_sdk/lib/libhil.so",
    "libhil.so",
];

/// The environment variable naming the library when `hil_library` is not given.
pub const LIBRARY_ENV: &str = "QUANSER_HIL_LIBRARY";

#[derive(Debug, thiserror::Error)]
pub enum HilError {
    #[error("cannot load the Quanser HIL library: {tried} (install the HIL SDK, or give -p hil_library:=PATH or {LIBRARY_ENV}=PATH)")]
    Library { tried: String },
    #[error("the Quanser HIL library {path} has no symbol `{symbol}` (an SDK too old, or not libhil.so)")]
    Symbol { path: String, symbol: &'static str },
    #[error("{call}: {text} (HIL error -{code})")]
    Call { call: &'static str, code: i32, text: String },
    #[error("hil_task_read: returned {0} samples, not 1 (the task stopped or finished): no fresh sample, motor stopped")]
    TaskRead(i32),
}

impl HilError {
    /// The positive QERR code of a failed call.
    pub fn code(&self) -> Option<i32> {
        if let HilError::Call { code, .. } = self { Some(*code) } else { None }
    }
}

struct Fns {
    open: HilOpen,
    close: HilClose,
    set_encoder_counts: HilSetEncoderCounts,
    read: HilRead,
    write: HilWrite,
    task_create_reader: HilTaskCreateReader,
    task_set_buffer_overflow_mode: HilTaskSetBufferOverflowMode,
    task_get_buffer_overflows: HilTaskGetBufferOverflows,
    task_start: HilTaskStart,
    task_read: HilTaskRead,
    task_stop: HilTaskOp,
    task_delete: HilTaskOp,
    watchdog_set_analog_expiration_state: HilWatchdogSetAnalog,
    watchdog_set_digital_expiration_state: HilWatchdogSetDigital,
    watchdog_start: HilWatchdogStart,
    watchdog_reload: HilCardOp,
    watchdog_is_expired: HilCardOp,
    watchdog_stop: HilCardOp,
    watchdog_clear: HilCardOp,
    msg_get_error_message: MsgGetErrorMessageA,
}

/// The loaded SDK. Its libraries are never unloaded (see [`open_library`]), so the function
/// pointers stay valid for the process's life.
pub struct Hil {
    path: PathBuf,
    fns: Fns,
}

impl std::fmt::Debug for Hil {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Hil").field("path", &self.path).finish()
    }
}

/// Load a library for the rest of the process: it is leaked, never unloaded. The SDK runs threads
/// of its own (USB transfers, the card's driver) that may still be running after `hil_close`, and
/// unloading their code under them would crash the process; a lab process loads it once or twice.
fn open_library(path: &Path) -> Result<&'static Library, String> {
    // SAFETY: loading a shared library runs its initialisers; we load only the library the user
    // named (hil_library, QUANSER_HIL_LIBRARY) or the SDK's own install locations, which is the
    // documented way to use the SDK. Nothing else is loaded.
    let lib = unsafe { Library::new(path) }.map_err(|e| e.to_string())?;
    Ok(Box::leak(Box::new(lib)))
}

/// The first of `candidates` that loads; else every path tried with its own error.
fn load_first(candidates: &[PathBuf]) -> Result<(PathBuf, &'static Library), HilError> {
    let mut tried = Vec::new();
    for path in candidates {
        match open_library(path) {
            Ok(lib) => return Ok((path.clone(), lib)),
            // dlerror's text usually starts with the path; name it where it does not.
            Err(e) if e.contains(&*path.to_string_lossy()) => tried.push(e),
            Err(e) => tried.push(format!("{}: {e}", path.display())),
        }
    }
    Err(HilError::Library { tried: tried.join("; ") })
}

fn symbol<T: Copy>(libs: &[&'static Library], path: &Path, name: &'static str) -> Result<T, HilError> {
    for lib in libs {
        // SAFETY: `T` is the function type `hil.h` / `quanser_messages.h` declare for `name` (the
        // type aliases above, checked against the headers); the pointer is copied out, and the
        // library is never unloaded (`open_library`).
        if let Ok(sym) = unsafe { lib.get::<T>(name.as_bytes()) } {
            return Ok(*sym);
        }
    }
    Err(HilError::Symbol { path: path.display().to_string(), symbol: name })
}

impl Hil {
    /// Load `explicit`, else `$QUANSER_HIL_LIBRARY`, else the first of [`SDK_LOCATIONS`] that loads.
    pub fn load(explicit: Option<&Path>) -> Result<Arc<Hil>, HilError> {
        let candidates: Vec<PathBuf> = match (explicit, std::env::var_os(LIBRARY_ENV)) {
            (Some(p), _) => vec![p.to_path_buf()],
            (None, Some(p)) if !p.is_empty() => vec![PathBuf::from(p)],
            _ => SDK_LOCATIONS.iter().map(PathBuf::from).collect(),
        };
        let (path, lib) = load_first(&candidates)?;
        let mut libs = vec![lib];
        // msg_get_error_messageA is declared in quanser_messages.h; the SDK's examples link
        // libquanser_common next to libhil, so look there too.
        if symbol::<MsgGetErrorMessageA>(&libs, &path, "msg_get_error_messageA").is_err() {
            let dir = path.parent().filter(|d| !d.as_os_str().is_empty());
            for name in ["libquanser_common.so", "libquanser_runtime.so"] {
                let candidate = dir.map_or_else(|| PathBuf::from(name), |d| d.join(name));
                if let Ok(extra) = open_library(&candidate) {
                    libs.push(extra);
                }
            }
        }
        let fns = Fns {
            open: symbol(&libs, &path, "hil_open")?,
            close: symbol(&libs, &path, "hil_close")?,
            set_encoder_counts: symbol(&libs, &path, "hil_set_encoder_counts")?,
            read: symbol(&libs, &path, "hil_read")?,
            write: symbol(&libs, &path, "hil_write")?,
            task_create_reader: symbol(&libs, &path, "hil_task_create_reader")?,
            task_set_buffer_overflow_mode: symbol(&libs, &path, "hil_task_set_buffer_overflow_mode")?,
            task_get_buffer_overflows: symbol(&libs, &path, "hil_task_get_buffer_overflows")?,
            task_start: symbol(&libs, &path, "hil_task_start")?,
            task_read: symbol(&libs, &path, "hil_task_read")?,
            task_stop: symbol(&libs, &path, "hil_task_stop")?,
            task_delete: symbol(&libs, &path, "hil_task_delete")?,
            watchdog_set_analog_expiration_state: symbol(&libs, &path, "hil_watchdog_set_analog_expiration_state")?,
            watchdog_set_digital_expiration_state: symbol(&libs, &path, "hil_watchdog_set_digital_expiration_state")?,
            watchdog_start: symbol(&libs, &path, "hil_watchdog_start")?,
            watchdog_reload: symbol(&libs, &path, "hil_watchdog_reload")?,
            watchdog_is_expired: symbol(&libs, &path, "hil_watchdog_is_expired")?,
            watchdog_stop: symbol(&libs, &path, "hil_watchdog_stop")?,
            watchdog_clear: symbol(&libs, &path, "hil_watchdog_clear")?,
            msg_get_error_message: symbol(&libs, &path, "msg_get_error_messageA")?,
        };
        Ok(Arc::new(Hil { path, fns }))
    }

    /// The library that was loaded.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The SDK's own text for a (positive or negative) error code.
    pub fn error_text(&self, code: i32) -> String {
        let mut buffer = vec![0 as c_char; 512];
        // SAFETY: the buffer is writable for `length` chars, as msg_get_error_messageA requires; a
        // null locale means the default one (the SDK's examples pass NULL).
        let result = unsafe { (self.fns.msg_get_error_message)(std::ptr::null(), -code.abs(), buffer.as_mut_ptr(), buffer.len()) };
        if result < 0 {
            return format!("unknown HIL error (msg_get_error_messageA returned {result})");
        }
        let bytes: Vec<u8> = buffer.iter().take_while(|c| **c != 0).map(|c| *c as u8).collect();
        String::from_utf8_lossy(&bytes).trim().to_string()
    }

    fn check(&self, call: &'static str, result: TError) -> Result<TError, HilError> {
        if result < 0 { Err(HilError::Call { call, code: -result, text: self.error_text(result) }) } else { Ok(result) }
    }

    /// `hil_open(card_type, card_identifier, &card)`.
    pub fn open(self: &Arc<Self>, card_type: &str, card_identifier: &str) -> Result<Card, HilError> {
        let bad = |_| HilError::Call { call: "hil_open", code: 4, text: "card type or identifier contains a NUL byte".into() };
        let (kind, id) = (CString::new(card_type).map_err(bad)?, CString::new(card_identifier).map_err(bad)?);
        let mut handle: Handle = std::ptr::null_mut();
        // SAFETY: both strings are NUL-terminated and outlive the call; `handle` is a valid
        // out-pointer for the t_card.
        let result = unsafe { (self.fns.open)(kind.as_ptr(), id.as_ptr(), &mut handle) };
        self.check("hil_open", result)?;
        Ok(Card { hil: self.clone(), handle, task: None })
    }
}

/// An open card and its task (at most one). Dropping it stops and deletes the task and closes the
/// card; the outputs are made safe by the caller first (the bridge's rig).
pub struct Card {
    hil: Arc<Hil>,
    handle: Handle,
    task: Option<Handle>,
}

impl std::fmt::Debug for Card {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Card").field("library", &self.hil.path).field("task", &self.task.is_some()).finish()
    }
}

// SAFETY: a card handle may be used from any thread; `Card` is used by one thread at a time (it is
// moved into the bridge's I/O thread, `&mut self` on every call), so no call races another.
unsafe impl Send for Card {}

/// Inputs of one sample of the reader task.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TaskSample {
    pub analog: Vec<f64>,
    pub encoders: Vec<i32>,
    pub digital: Vec<bool>,
    pub other: Vec<f64>,
}

/// The channels of a reader task.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Channels {
    pub analog: Vec<u32>,
    pub encoders: Vec<u32>,
    pub digital: Vec<u32>,
    pub other: Vec<u32>,
}

fn ptr_or_null<T>(v: &[T]) -> *const T {
    if v.is_empty() { std::ptr::null() } else { v.as_ptr() }
}
fn mut_ptr_or_null<T>(v: &mut [T]) -> *mut T {
    if v.is_empty() { std::ptr::null_mut() } else { v.as_mut_ptr() }
}

impl Card {
    pub fn hil(&self) -> &Arc<Hil> {
        &self.hil
    }

    fn check(&self, call: &'static str, result: TError) -> Result<TError, HilError> {
        self.hil.check(call, result)
    }

    /// `hil_set_encoder_counts`.
    pub fn set_encoder_counts(&mut self, channels: &[u32], counts: &[i32]) -> Result<(), HilError> {
        assert_eq!(channels.len(), counts.len());
        // SAFETY: both arrays hold `channels.len()` elements and outlive the call.
        let r = unsafe { (self.hil.fns.set_encoder_counts)(self.handle, channels.as_ptr(), channels.len() as c_uint, counts.as_ptr()) };
        self.check("hil_set_encoder_counts", r).map(drop)
    }

    /// `hil_read`: one immediate read of the given channels (no task).
    pub fn read(&mut self, ch: &Channels) -> Result<TaskSample, HilError> {
        let mut s = TaskSample {
            analog: vec![0.0; ch.analog.len()],
            encoders: vec![0; ch.encoders.len()],
            digital: Vec::new(),
            other: vec![0.0; ch.other.len()],
        };
        let mut digital = vec![0 as c_char; ch.digital.len()];
        // SAFETY: every channel array and its buffer have the same length, passed as the count;
        // empty ones are NULL with count 0, as hil.h allows.
        let r = unsafe {
            (self.hil.fns.read)(
                self.handle,
                ptr_or_null(&ch.analog),
                ch.analog.len() as c_uint,
                ptr_or_null(&ch.encoders),
                ch.encoders.len() as c_uint,
                ptr_or_null(&ch.digital),
                ch.digital.len() as c_uint,
                ptr_or_null(&ch.other),
                ch.other.len() as c_uint,
                mut_ptr_or_null(&mut s.analog),
                mut_ptr_or_null(&mut s.encoders),
                mut_ptr_or_null(&mut digital),
                mut_ptr_or_null(&mut s.other),
            )
        };
        self.check("hil_read", r)?;
        s.digital = digital.iter().map(|d| *d != 0).collect();
        Ok(s)
    }

    /// `hil_write` of analog, digital and other outputs at once (no PWM).
    pub fn write(&mut self, analog: &[(u32, f64)], digital: &[(u32, bool)], other: &[(u32, f64)]) -> Result<(), HilError> {
        let (a_ch, a_v): (Vec<u32>, Vec<f64>) = analog.iter().copied().unzip();
        let (d_ch, d_v): (Vec<u32>, Vec<c_char>) = digital.iter().map(|(c, v)| (*c, c_char::from(*v))).unzip();
        let (o_ch, o_v): (Vec<u32>, Vec<f64>) = other.iter().copied().unzip();
        // SAFETY: every channel array and its value array have the same length, passed as the
        // count; empty ones are NULL with count 0.
        let r = unsafe {
            (self.hil.fns.write)(
                self.handle,
                ptr_or_null(&a_ch),
                a_ch.len() as c_uint,
                std::ptr::null(),
                0,
                ptr_or_null(&d_ch),
                d_ch.len() as c_uint,
                ptr_or_null(&o_ch),
                o_ch.len() as c_uint,
                ptr_or_null(&a_v),
                std::ptr::null(),
                ptr_or_null(&d_v),
                ptr_or_null(&o_v),
            )
        };
        self.check("hil_write", r).map(drop)
    }

    /// The watchdog's expiration states: these analog outputs go to `volts` and these digital
    /// outputs LOW when it expires.
    pub fn watchdog_set_expiration(&mut self, analog: &[(u32, f64)], digital_low: &[u32]) -> Result<(), HilError> {
        let (a_ch, a_v): (Vec<u32>, Vec<f64>) = analog.iter().copied().unzip();
        let states = vec![DIGITAL_STATE_LOW; digital_low.len()];
        // SAFETY: channel and state arrays have the given lengths and outlive the calls.
        let r =
            unsafe { (self.hil.fns.watchdog_set_analog_expiration_state)(self.handle, a_ch.as_ptr(), a_ch.len() as c_uint, a_v.as_ptr()) };
        self.check("hil_watchdog_set_analog_expiration_state", r)?;
        // SAFETY: as above.
        let r = unsafe {
            (self.hil.fns.watchdog_set_digital_expiration_state)(
                self.handle,
                digital_low.as_ptr(),
                digital_low.len() as c_uint,
                states.as_ptr(),
            )
        };
        self.check("hil_watchdog_set_digital_expiration_state", r).map(drop)
    }

    /// `hil_watchdog_start(card, timeout)`.
    pub fn watchdog_start(&mut self, timeout_s: f64) -> Result<(), HilError> {
        // SAFETY: a valid open card handle.
        let r = unsafe { (self.hil.fns.watchdog_start)(self.handle, timeout_s) };
        self.check("hil_watchdog_start", r).map(drop)
    }

    /// `hil_watchdog_reload`: true if reloaded in time, false if it had already expired.
    pub fn watchdog_reload(&mut self) -> Result<bool, HilError> {
        // SAFETY: a valid open card handle.
        let r = unsafe { (self.hil.fns.watchdog_reload)(self.handle) };
        self.check("hil_watchdog_reload", r).map(|r| r == 1)
    }

    /// `hil_watchdog_is_expired`.
    pub fn watchdog_is_expired(&mut self) -> Result<bool, HilError> {
        // SAFETY: a valid open card handle.
        let r = unsafe { (self.hil.fns.watchdog_is_expired)(self.handle) };
        self.check("hil_watchdog_is_expired", r).map(|r| r == 1)
    }

    /// `hil_watchdog_stop` then `hil_watchdog_clear` (the outputs are usable again).
    pub fn watchdog_stop(&mut self) -> Result<(), HilError> {
        // SAFETY: a valid open card handle.
        let r = unsafe { (self.hil.fns.watchdog_stop)(self.handle) };
        self.check("hil_watchdog_stop", r)?;
        // SAFETY: as above.
        let r = unsafe { (self.hil.fns.watchdog_clear)(self.handle) };
        self.check("hil_watchdog_clear", r).map(drop)
    }

    /// `hil_task_create_reader` + `hil_task_set_buffer_overflow_mode(OVERWRITE)` +
    /// `hil_task_start(HARDWARE_CLOCK_0, frequency, infinite)`.
    pub fn start_reader(&mut self, buffer_samples: u32, ch: &Channels, frequency: f64) -> Result<(), HilError> {
        assert!(self.task.is_none(), "one task per card");
        let mut task: Handle = std::ptr::null_mut();
        // SAFETY: channel arrays with their lengths (NULL when empty), a valid out-pointer for the task.
        let r = unsafe {
            (self.hil.fns.task_create_reader)(
                self.handle,
                buffer_samples,
                ptr_or_null(&ch.analog),
                ch.analog.len() as c_uint,
                ptr_or_null(&ch.encoders),
                ch.encoders.len() as c_uint,
                ptr_or_null(&ch.digital),
                ch.digital.len() as c_uint,
                ptr_or_null(&ch.other),
                ch.other.len() as c_uint,
                &mut task,
            )
        };
        self.check("hil_task_create_reader", r)?;
        self.task = Some(task);
        // SAFETY: `task` was just created by hil_task_create_reader.
        let r = unsafe { (self.hil.fns.task_set_buffer_overflow_mode)(task, BUFFER_MODE_OVERWRITE_ON_OVERFLOW) };
        self.check("hil_task_set_buffer_overflow_mode", r)?;
        // SAFETY: as above; num_samples = (t_uint32) -1 means "run until stopped", as in the
        // SDK's examples.
        let r = unsafe { (self.hil.fns.task_start)(task, HARDWARE_CLOCK_0, frequency, u32::MAX) };
        self.check("hil_task_start", r).map(drop)
    }

    /// `hil_task_read(task, 1, …)`: blocks until the next sample of the hardware clock.
    pub fn task_read(&mut self, ch: &Channels, out: &mut TaskSample) -> Result<(), HilError> {
        let task = self.task.expect("task started");
        out.analog.resize(ch.analog.len(), 0.0);
        out.encoders.resize(ch.encoders.len(), 0);
        out.other.resize(ch.other.len(), 0.0);
        let mut digital = [0 as c_char; 8];
        assert!(ch.digital.len() <= digital.len());
        // SAFETY: each buffer holds one sample of its channels (num_samples = 1), NULL when the task
        // has no channel of that kind.
        let r = unsafe {
            (self.hil.fns.task_read)(
                task,
                1,
                mut_ptr_or_null(&mut out.analog),
                mut_ptr_or_null(&mut out.encoders),
                if ch.digital.is_empty() { std::ptr::null_mut() } else { digital.as_mut_ptr() },
                mut_ptr_or_null(&mut out.other),
            )
        };
        // It returns the number of samples read: 0 means the task stopped or finished and the
        // buffers hold nothing new, so the loop must not run on the last sample's angles.
        if self.check("hil_task_read", r)? != 1 {
            return Err(HilError::TaskRead(r));
        }
        out.digital.clear();
        out.digital.extend(digital[..ch.digital.len()].iter().map(|d| *d != 0));
        Ok(())
    }

    /// `hil_task_get_buffer_overflows`: samples lost since the task started.
    pub fn task_overflows(&mut self) -> Result<u32, HilError> {
        let task = self.task.expect("task started");
        // SAFETY: a task created on this card.
        let r = unsafe { (self.hil.fns.task_get_buffer_overflows)(task) };
        self.check("hil_task_get_buffer_overflows", r).map(|n| n as u32)
    }

    /// `hil_task_stop` + `hil_task_delete`, if a task runs.
    pub fn stop_task(&mut self) -> Result<(), HilError> {
        let Some(task) = self.task.take() else { return Ok(()) };
        // SAFETY: a task created on this card, stopped and deleted once (taken out of `self.task`).
        let stopped = unsafe { (self.hil.fns.task_stop)(task) };
        // SAFETY: as above.
        let deleted = unsafe { (self.hil.fns.task_delete)(task) };
        self.check("hil_task_stop", stopped)?;
        self.check("hil_task_delete", deleted).map(drop)
    }

    /// `hil_close` (after stopping the task). Also done on drop.
    pub fn close(mut self) -> Result<(), HilError> {
        let task = self.stop_task();
        let handle = std::mem::replace(&mut self.handle, std::ptr::null_mut());
        // SAFETY: the handle came from hil_open and is closed once (nulled above, so Drop skips it).
        let r = unsafe { (self.hil.fns.close)(handle) };
        task?;
        self.check("hil_close", r).map(drop)
    }
}

impl Drop for Card {
    fn drop(&mut self) {
        let _ = self.stop_task();
        if !self.handle.is_null() {
            // SAFETY: the handle came from hil_open and was not closed (close() nulls it).
            unsafe { (self.hil.fns.close)(self.handle) };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_load_names_every_path_tried_with_its_own_error() {
        let candidates = [PathBuf::from("/nonexistent/a/libhil.so"), PathBuf::from("/nonexistent/b/libhil.so")];
        let e = load_first(&candidates).unwrap_err().to_string();
        for path in &candidates {
            let at = e.find(&*path.to_string_lossy()).unwrap_or_else(|| panic!("{path:?} missing from {e}"));
            assert!(e[at..].split(';').next().unwrap().contains("No such file"), "{path:?} without its error: {e}");
        }
    }
}
