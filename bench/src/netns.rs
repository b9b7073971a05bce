//! Two hosts on one machine, for the two-host benchmark and tests (root only): two network
//! namespaces joined by a veth pair, `10.<x>.<y>.1/30` and `.2`, and a way to run a process in
//! one of them with its own empty tmpfs on /dev/shm and on the iceoryx2 folder. A network
//! namespace isolates neither (both are plain folders of the one mount namespace): without the
//! tmpfs mounts, two processes in two namespaces could still meet through shared memory.
//!
//! ```no_run
//! use hil_bench::netns::HostPair;
//!
//! let pair = HostPair::new().unwrap(); // root only
//! let (program, args) = pair.a.command("/tmp/iox2", "hil", &["plant", "--transport", "zenoh"]);
//! // `program args...` runs `hil plant ...` on host A; the namespaces go with `pair`.
//! # let _ = (program, args);
//! ```

use std::process::Command;
use std::sync::atomic::{AtomicU32, Ordering};

use thiserror::Error;

#[derive(Debug, Error)]
pub enum NetnsError {
    #[error(
        "two network namespaces need root (CAP_SYS_ADMIN and CAP_NET_ADMIN): run as root, as CI \
         does"
    )]
    NotRoot,
    #[error("`{command}` failed: {stderr}")]
    Command { command: String, stderr: String },
    #[error("`{program}` is not there ({source}): install {package}")]
    Missing {
        program: &'static str,
        package: &'static str,
        source: std::io::Error,
    },
}

/// One of the two hosts: a network namespace with one end of the veth pair.
#[derive(Debug, Clone)]
pub struct Host {
    /// The namespace's name (`ip netns`).
    pub netns: String,
    /// Its end of the veth pair.
    pub veth: String,
    /// Its address on the pair, e.g. `10.201.3.1`.
    pub addr: String,
}

impl Host {
    /// `program args` that run `exe args` in this host's namespace with empty tmpfs mounts on
    /// /dev/shm and on `iox2_root` (an absolute folder, made if missing), in a mount namespace of
    /// its own (`unshare --mount`: nothing of it is seen outside).
    pub fn command(&self, iox2_root: &str, exe: &str, args: &[&str]) -> (String, Vec<String>) {
        let mut v: Vec<String> = [
            "netns",
            "exec",
            &self.netns,
            "unshare",
            "--mount",
            "sh",
            "-c",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        // `exec "$@"`: the process keeps the pid the supervisor knows, so signals reach it.
        // `$0` is the iceoryx2 folder, `$@` the command.
        v.push(
            "mkdir -p \"$0\" && mount -t tmpfs hil-shm /dev/shm && mount -t tmpfs hil-iox2 \"$0\" \
             && exec \"$@\""
                .into(),
        );
        v.push(iox2_root.into());
        v.push(exe.into());
        v.extend(args.iter().map(|s| s.to_string()));
        ("ip".into(), v)
    }

    /// Runs `ip ARGS` in this host's namespace (e.g. `link set <veth> down`).
    pub fn ip(&self, args: &[&str]) -> Result<(), NetnsError> {
        let mut all = vec!["netns", "exec", &self.netns, "ip"];
        all.extend_from_slice(args);
        ip(&all)
    }
}

/// Two hosts joined by a veth pair; both namespaces are deleted on drop.
#[derive(Debug)]
pub struct HostPair {
    pub a: Host,
    pub b: Host,
}

/// Runs `ip ARGS`; its stderr in the error.
pub fn ip(args: &[&str]) -> Result<(), NetnsError> {
    let out = Command::new("ip")
        .args(args)
        .output()
        .map_err(|source| NetnsError::Missing {
            program: "ip",
            package: "iproute2",
            source,
        })?;
    if out.status.success() {
        Ok(())
    } else {
        Err(NetnsError::Command {
            command: format!("ip {}", args.join(" ")),
            stderr: String::from_utf8_lossy(&out.stderr).trim().to_owned(),
        })
    }
}

impl HostPair {
    /// Creates the pair: names and addresses unique to this process and call (pid and a
    /// counter), so that tests running in parallel never share one.
    pub fn new() -> Result<Self, NetnsError> {
        // Safety: geteuid has no preconditions.
        if unsafe { libc::geteuid() } != 0 {
            return Err(NetnsError::NotRoot);
        }
        if let Err(source) = Command::new("unshare").arg("--version").output() {
            return Err(NetnsError::Missing {
                program: "unshare",
                package: "util-linux",
                source,
            });
        }
        static N: AtomicU32 = AtomicU32::new(0);
        let n = N.fetch_add(1, Ordering::Relaxed);
        let pid = std::process::id();
        let tag = format!("{}x{n}", pid % 100_000);
        // A /30 of 10.0.0.0/8 per pair: 2^22 of them, chosen by pid and counter.
        let k = (pid.wrapping_mul(64) + n) % (1 << 22);
        let base = k * 4;
        let octets = |host: u32| {
            let a = base + host;
            format!("10.{}.{}.{}", (a >> 16) & 255, (a >> 8) & 255, a & 255)
        };
        let pair = HostPair {
            a: Host {
                netns: format!("hil{tag}a"),
                veth: format!("hv{tag}a"),
                addr: octets(1),
            },
            b: Host {
                netns: format!("hil{tag}b"),
                veth: format!("hv{tag}b"),
                addr: octets(2),
            },
        };
        // From here on, drop removes whatever was made.
        pair.build()?;
        Ok(pair)
    }

    fn build(&self) -> Result<(), NetnsError> {
        let (a, b) = (&self.a, &self.b);
        ip(&["netns", "add", &a.netns])?;
        ip(&["netns", "add", &b.netns])?;
        ip(&[
            "link", "add", &a.veth, "netns", &a.netns, "type", "veth", "peer", "name", &b.veth,
            "netns", &b.netns,
        ])?;
        for h in [a, b] {
            h.ip(&["addr", "add", &format!("{}/30", h.addr), "dev", &h.veth])?;
            h.ip(&["link", "set", &h.veth, "up"])?;
            h.ip(&["link", "set", "lo", "up"])?;
        }
        Ok(())
    }
}

impl Drop for HostPair {
    fn drop(&mut self) {
        // Deleting a namespace deletes its end of the veth pair, and with it the other end.
        for h in [&self.a, &self.b] {
            let _ = ip(&["netns", "delete", &h.netns]);
        }
    }
}
