//! A small MSP v1 client: the MultiWii Serial Protocol Betaflight speaks on its UARTs, here
//! its UART1 over TCP. The vehicle uses it off the real-time loop, as a ground station does: to
//! know that Betaflight is up (it answers only once its init is done and its sensors exist),
//! whether it may arm and why not, and what it believes (attitude, accelerometer, altitude).
//!
//! Frames: request `$M<` length command payload checksum, answer `$M>` (or `$M!` for a command
//! it does not know), the checksum being the XOR of length, command and payload
//! (`src/main/msp/msp_serial.c`). Nothing here enters Betaflight's CLI (a `#`), which would
//! disable arming.

use std::io::{self, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::time::{Duration, Instant};

use thiserror::Error;

pub const MSP_API_VERSION: u8 = 1;
pub const MSP_RAW_IMU: u8 = 102;
pub const MSP_MOTOR: u8 = 104;
pub const MSP_ATTITUDE: u8 = 108;
pub const MSP_ALTITUDE: u8 = 109;
pub const MSP_STATUS_EX: u8 = 150;

#[derive(Debug, Error)]
pub enum MspError {
    #[error("MSP at {addr}: cannot connect: {source}")]
    Connect { addr: SocketAddr, source: io::Error },
    #[error("MSP at {addr}: {source}")]
    Io { addr: SocketAddr, source: io::Error },
    #[error("MSP at {addr}: no answer to command {command} within {waited_ms} ms")]
    Timeout {
        addr: SocketAddr,
        command: u8,
        waited_ms: u64,
    },
    #[error("MSP at {addr}: the connection was closed")]
    Closed { addr: SocketAddr },
    #[error("MSP at {addr}: Betaflight does not know command {command}")]
    Unknown { addr: SocketAddr, command: u8 },
}

/// One frame taken off the stream.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Frame {
    Answer {
        command: u8,
        payload: Vec<u8>,
    },
    /// `$M!`: the command is not supported.
    Error {
        command: u8,
    },
}

/// The receiving half of MSP v1: bytes in, whole frames out. Bytes that are not part of a
/// frame with a good checksum are skipped and counted.
#[derive(Debug, Default)]
pub struct Parser {
    buf: Vec<u8>,
    pub skipped: u64,
}

impl Parser {
    pub fn feed(&mut self, bytes: &[u8], out: &mut Vec<Frame>) {
        self.buf.extend_from_slice(bytes);
        loop {
            let Some(start) = self.buf.windows(2).position(|w| w == b"$M") else {
                // Keep a lone trailing `$`: it may start the next frame.
                let keep = usize::from(self.buf.last() == Some(&b'$'));
                self.skipped += (self.buf.len() - keep) as u64;
                self.buf.drain(..self.buf.len() - keep);
                return;
            };
            self.skipped += start as u64;
            self.buf.drain(..start);
            if self.buf.len() < 5 {
                return;
            }
            let (kind, len, command) = (self.buf[2], usize::from(self.buf[3]), self.buf[4]);
            if kind != b'>' && kind != b'!' && kind != b'<' {
                self.skip_one();
                continue;
            }
            if self.buf.len() < 6 + len {
                return;
            }
            let payload = &self.buf[5..5 + len];
            let sum = payload.iter().fold(self.buf[3] ^ command, |a, b| a ^ b);
            if sum != self.buf[5 + len] {
                self.skip_one();
                continue;
            }
            match kind {
                b'>' => out.push(Frame::Answer {
                    command,
                    payload: payload.to_vec(),
                }),
                b'!' => out.push(Frame::Error { command }),
                // Our own request echoed back would be a loop somewhere: not an answer.
                _ => {}
            }
            self.buf.drain(..6 + len);
        }
    }

    fn skip_one(&mut self) {
        self.skipped += 1;
        self.buf.drain(..1);
    }
}

/// An MSP v1 request of `command` with no payload.
pub fn request(command: u8) -> [u8; 6] {
    [b'$', b'M', b'<', 0, command, command]
}

/// A connection to one Betaflight.
pub struct Client {
    addr: SocketAddr,
    stream: TcpStream,
    parser: Parser,
    frames: Vec<Frame>,
}

impl Client {
    pub fn connect(addr: SocketAddr, timeout: Duration) -> Result<Self, MspError> {
        let stream = TcpStream::connect_timeout(&addr, timeout)
            .map_err(|source| MspError::Connect { addr, source })?;
        let _ = stream.set_nodelay(true);
        Ok(Self {
            addr,
            stream,
            parser: Parser::default(),
            frames: Vec::new(),
        })
    }

    /// Sends every command in `commands`, then waits up to `timeout` for all their answers,
    /// returned in the same order. Answers to anything else are dropped.
    pub fn ask(&mut self, commands: &[u8], timeout: Duration) -> Result<Vec<Vec<u8>>, MspError> {
        let io = |source| MspError::Io {
            addr: self.addr,
            source,
        };
        let mut bytes = Vec::with_capacity(6 * commands.len());
        for c in commands {
            bytes.extend_from_slice(&request(*c));
        }
        self.stream.write_all(&bytes).map_err(io)?;
        let mut answers: Vec<Option<Vec<u8>>> = vec![None; commands.len()];
        let until = Instant::now() + timeout;
        let mut buf = [0u8; 512];
        while answers.iter().any(Option::is_none) {
            for f in self.frames.drain(..) {
                match f {
                    Frame::Answer { command, payload } => {
                        if let Some(i) = (0..commands.len())
                            .find(|i| commands[*i] == command && answers[*i].is_none())
                        {
                            answers[i] = Some(payload);
                        }
                    }
                    Frame::Error { command } if commands.contains(&command) => {
                        return Err(MspError::Unknown {
                            addr: self.addr,
                            command,
                        });
                    }
                    Frame::Error { .. } => {}
                }
            }
            if !answers.iter().any(Option::is_none) {
                break;
            }
            let left = until.saturating_duration_since(Instant::now());
            if left.is_zero() {
                let missing = (0..commands.len()).find(|i| answers[*i].is_none());
                return Err(MspError::Timeout {
                    addr: self.addr,
                    command: missing.map_or(0, |i| commands[i]),
                    waited_ms: timeout.as_millis() as u64,
                });
            }
            self.stream
                .set_read_timeout(Some(left.max(Duration::from_millis(1))))
                .map_err(|source| MspError::Io {
                    addr: self.addr,
                    source,
                })?;
            match self.stream.read(&mut buf) {
                Ok(0) => return Err(MspError::Closed { addr: self.addr }),
                Ok(n) => self.parser.feed(&buf[..n], &mut self.frames),
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::WouldBlock
                            | io::ErrorKind::TimedOut
                            | io::ErrorKind::Interrupted
                    ) => {}
                Err(e) => {
                    return Err(MspError::Io {
                        addr: self.addr,
                        source: e,
                    });
                }
            }
        }
        Ok(answers.into_iter().map(Option::unwrap_or_default).collect())
    }
}

fn u16_at(p: &[u8], i: usize) -> Option<u16> {
    Some(u16::from_le_bytes([*p.get(i)?, *p.get(i + 1)?]))
}

fn i16_at(p: &[u8], i: usize) -> Option<i16> {
    u16_at(p, i).map(|v| v as i16)
}

fn u32_at(p: &[u8], i: usize) -> Option<u32> {
    Some(u32::from_le_bytes([
        *p.get(i)?,
        *p.get(i + 1)?,
        *p.get(i + 2)?,
        *p.get(i + 3)?,
    ]))
}

/// What MSP_STATUS_EX says (`msp.c`): the active modes (bit 0 is ARM, set while armed; bit 1
/// ANGLE), and why arming is refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Status {
    /// The PID task's period as its scheduler measured it (µs).
    pub pid_cycle_us: u16,
    pub mode_flags: u32,
    pub arming_disabled: u32,
}

impl Status {
    pub fn parse(p: &[u8]) -> Option<Self> {
        let mode_flags = u32_at(p, 6)?;
        // cycle time, i2c errors, sensors (2 bytes each), modes (4), pid profile (1), load (2),
        // profile count, rate profile (1 each), then the extra mode bytes and their count.
        let extra = usize::from(*p.get(15)?);
        let flags_at = 16 + extra + 1;
        Some(Self {
            pid_cycle_us: u16_at(p, 0)?,
            mode_flags,
            arming_disabled: u32_at(p, flags_at)?,
        })
    }

    pub fn armed(&self) -> bool {
        self.mode_flags & 1 != 0
    }

    pub fn angle_mode(&self) -> bool {
        self.mode_flags & 2 != 0
    }
}

/// The names of Betaflight 4.6's arming-disable flags, by bit (`runtime_config.h`).
pub const ARMING_DISABLE_NAMES: [&str; 29] = [
    "NO_GYRO",
    "FAILSAFE",
    "RX_FAILSAFE",
    "NOT_DISARMED",
    "BOXFAILSAFE",
    "RUNAWAY_TAKEOFF",
    "CRASH_DETECTED",
    "THROTTLE",
    "ANGLE",
    "BOOT_GRACE_TIME",
    "NOPREARM",
    "LOAD",
    "CALIBRATING",
    "CLI",
    "CMS_MENU",
    "BST",
    "MSP",
    "PARALYZE",
    "GPS",
    "RESC",
    "DSHOT_TELEM",
    "REBOOT_REQUIRED",
    "DSHOT_BITBANG",
    "ACC_CALIBRATION",
    "MOTOR_PROTOCOL",
    "CRASHFLIP",
    "ALTHOLD",
    "POSHOLD",
    "ARM_SWITCH",
];

/// `flags` as names joined by `, ` (`none` for 0).
pub fn arming_disable_names(flags: u32) -> String {
    if flags == 0 {
        return "none".into();
    }
    (0..32)
        .filter(|b| flags & (1 << b) != 0)
        .map(|b| {
            ARMING_DISABLE_NAMES
                .get(b)
                .map_or_else(|| format!("bit {b}"), |n| (*n).to_owned())
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// MSP_ATTITUDE: roll and pitch in degrees (sent in tenths), yaw in whole degrees (0..360).
pub fn parse_attitude(p: &[u8]) -> Option<[f64; 3]> {
    Some([
        f64::from(i16_at(p, 0)?) / 10.0,
        f64::from(i16_at(p, 2)?) / 10.0,
        f64::from(i16_at(p, 4)?),
    ])
}

/// MSP_RAW_IMU: the accelerometer (raw, 1 g = acc_1G) and the gyro (deg/s).
pub fn parse_raw_imu(p: &[u8]) -> Option<([i16; 3], [i16; 3])> {
    Some((
        [i16_at(p, 0)?, i16_at(p, 2)?, i16_at(p, 4)?],
        [i16_at(p, 6)?, i16_at(p, 8)?, i16_at(p, 10)?],
    ))
}

/// MSP_ALTITUDE: the estimated altitude above where it was armed or booted (m).
pub fn parse_altitude(p: &[u8]) -> Option<f64> {
    Some(f64::from(u32_at(p, 0)? as i32) / 100.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn answer(command: u8, payload: &[u8]) -> Vec<u8> {
        let len = payload.len() as u8;
        let sum = payload.iter().fold(len ^ command, |a, b| a ^ b);
        [b"$M>".as_slice(), &[len, command], payload, &[sum]].concat()
    }

    #[test]
    fn a_request_carries_its_checksum() {
        assert_eq!(request(150), [b'$', b'M', b'<', 0, 150, 150]);
    }

    #[test]
    fn frames_split_anywhere_and_surrounded_by_garbage_come_out_whole() {
        let mut bytes = b"xx$Mjunk".to_vec();
        bytes.extend(answer(108, &[1, 0, 2, 0, 3, 0]));
        bytes.extend(b"$M!\x00\x07\x07");
        bytes.extend(answer(1, &[0, 1, 47]));
        for cut in 0..bytes.len() {
            let mut p = Parser::default();
            let mut out = Vec::new();
            p.feed(&bytes[..cut], &mut out);
            p.feed(&bytes[cut..], &mut out);
            assert_eq!(
                out,
                vec![
                    Frame::Answer {
                        command: 108,
                        payload: vec![1, 0, 2, 0, 3, 0]
                    },
                    Frame::Error { command: 7 },
                    Frame::Answer {
                        command: 1,
                        payload: vec![0, 1, 47]
                    },
                ],
                "cut at {cut}"
            );
        }
    }

    #[test]
    fn a_frame_with_a_bad_checksum_is_skipped() {
        let mut bytes = answer(108, &[1, 2, 3, 4, 5, 6]);
        let last = bytes.len() - 1;
        bytes[last] ^= 0xff;
        bytes.extend(answer(109, &[0; 6]));
        let mut p = Parser::default();
        let mut out = Vec::new();
        p.feed(&bytes, &mut out);
        assert_eq!(out.len(), 1);
        assert!(p.skipped > 0);
    }

    #[test]
    fn status_ex_gives_the_modes_and_the_arming_disable_flags() {
        // Betaflight 4.6's layout, with one extra mode byte.
        let mut p = vec![250u8, 1, 0, 0, 0, 0];
        p.extend(3u32.to_le_bytes()); // ARM and ANGLE
        p.extend([0, 0, 0, 3, 0]); // pid profile, load, profile count, rate profile
        p.push(1); // one extra mode byte
        p.push(0xff);
        p.push(29); // flag count
        p.extend((1u32 << 9 | 1 << 12).to_le_bytes());
        p.extend([0, 0, 0, 4]);
        let s = Status::parse(&p).unwrap();
        assert!(s.armed() && s.angle_mode());
        assert_eq!(s.pid_cycle_us, 506);
        assert_eq!(
            arming_disable_names(s.arming_disabled),
            "BOOT_GRACE_TIME, CALIBRATING"
        );
        assert_eq!(arming_disable_names(0), "none");
        assert_eq!(arming_disable_names(1 << 30), "bit 30");
        assert_eq!(Status::parse(&p[..10]), None);
    }

    #[test]
    fn attitude_imu_and_altitude_parse_with_their_units() {
        let att = [
            (-123i16).to_le_bytes(),
            45i16.to_le_bytes(),
            350i16.to_le_bytes(),
        ]
        .concat();
        assert_eq!(parse_attitude(&att), Some([-12.3, 4.5, 350.0]));
        let imu: Vec<u8> = [256i16, -2, 3, 4, 5, 6, 0, 0, 0]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        assert_eq!(parse_raw_imu(&imu), Some(([256, -2, 3], [4, 5, 6])));
        let alt = [(-150i32).to_le_bytes().as_slice(), &[0, 0]].concat();
        assert_eq!(parse_altitude(&alt), Some(-1.5));
        assert_eq!(parse_altitude(&[1, 2]), None);
    }

    proptest! {
        #[test]
        fn any_bytes_are_parsed_or_skipped_without_panicking(
            chunks in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..40), 0..8)
        ) {
            let mut p = Parser::default();
            let mut out = Vec::new();
            for c in &chunks {
                p.feed(c, &mut out);
            }
            let _ = out.iter().filter_map(|f| match f {
                Frame::Answer { payload, .. } => Status::parse(payload),
                _ => None,
            }).count();
        }
    }
}
