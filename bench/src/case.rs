//! One case of the matrix: a law, a sync mode, a wait strategy and a transport.

use serde::Serialize;

#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Case {
    pub law: String,
    pub sync: String,
    pub wait: String,
    /// `iceoryx2`, `udp` or `uds`.
    pub transport: String,
}

impl Case {
    /// `lqr/triggered/spin/iceoryx2`.
    pub fn name(&self) -> String {
        format!(
            "{}/{}/{}/{}",
            self.law, self.sync, self.wait, self.transport
        )
    }

    /// The iceoryx2 case a baseline is compared with.
    pub fn on_iceoryx2(&self) -> Case {
        Case {
            transport: "iceoryx2".into(),
            ..self.clone()
        }
    }
}

/// The matrix: every law × sync × wait on iceoryx2, then the socket baselines of the first law
/// in every sync × wait (the same loop code, the transport swapped).
pub fn matrix(
    laws: &[String],
    syncs: &[String],
    waits: &[String],
    baselines: &[String],
) -> Vec<Case> {
    let mut cases = Vec::new();
    for law in laws {
        for sync in syncs {
            for wait in waits {
                cases.push(Case {
                    law: law.clone(),
                    sync: sync.clone(),
                    wait: wait.clone(),
                    transport: "iceoryx2".into(),
                });
            }
        }
    }
    if let Some(law) = laws.first() {
        for transport in baselines {
            for sync in syncs {
                for wait in waits {
                    cases.push(Case {
                        law: law.clone(),
                        sync: sync.clone(),
                        wait: wait.clone(),
                        transport: transport.clone(),
                    });
                }
            }
        }
    }
    cases
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_matrix_has_every_combination_and_baselines_of_the_first_law() {
        let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
        let m = matrix(
            &s(&["lqr", "fl"]),
            &s(&["free", "triggered"]),
            &s(&["sleep", "spin"]),
            &s(&["udp"]),
        );
        assert_eq!(m.len(), 2 * 2 * 2 + 2 * 2);
        assert_eq!(m[0].name(), "lqr/free/sleep/iceoryx2");
        assert!(
            m.iter()
                .filter(|c| c.transport == "udp")
                .all(|c| c.law == "lqr")
        );
        assert_eq!(
            m.last().unwrap().on_iceoryx2().name(),
            "lqr/triggered/spin/iceoryx2"
        );
    }
}
