//! One case of the matrix: a law, a sync mode, a wait strategy and a transport.

use serde::Serialize;

#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Case {
    /// One of ours (`lqr`, ...), or `external` (`external-N` when several): a program of the
    /// user's in the controller's place.
    pub law: String,
    pub sync: String,
    pub wait: String,
    /// `iceoryx2`, `udp` or `uds`; or `bridge`: the plant replaced by `hil bridge` and
    /// `hil vehicle`, MAVLink over UDP on 127.0.0.1 between them (lockstep only).
    pub transport: String,
    /// The user's controller program (its command line), for an `external` case.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub controller_cmd: Option<ExternalCmd>,
    /// The model in the quadrotor's place (`hil bench --fmu`), by its name: the case flies it
    /// under the external controller.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub model: Option<String>,
}

/// A user's controller program, as `hil bench --controller-cmd` was given it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ExternalCmd {
    /// As written.
    pub line: String,
    #[serde(skip)]
    pub program: std::path::PathBuf,
    #[serde(skip)]
    pub args: Vec<String>,
}

impl Case {
    /// `lqr/triggered/spin/iceoryx2`; a model's case `external@Pendulum/free/spin/iceoryx2`.
    pub fn name(&self) -> String {
        let law = match &self.model {
            Some(m) => format!("{}@{m}", self.law),
            None => self.law.clone(),
        };
        format!("{law}/{}/{}/{}", self.sync, self.wait, self.transport)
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
                    controller_cmd: None,
                    model: None,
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
                        controller_cmd: None,
                        model: None,
                    });
                }
            }
        }
    }
    cases
}

/// The bridge rows: `LAW/lockstep/WAIT/bridge` for each wait, each right after its iceoryx2 twin
/// `LAW/lockstep/WAIT/iceoryx2` (appended first unless the matrix has it), so that the two run
/// one after the other.
pub fn with_bridge(mut cases: Vec<Case>, law: &str, waits: &[String]) -> Vec<Case> {
    for wait in waits {
        let bridge = Case {
            law: law.to_owned(),
            sync: "lockstep".into(),
            wait: wait.clone(),
            transport: "bridge".into(),
            controller_cmd: None,
            model: None,
        };
        let twin = bridge.on_iceoryx2();
        match cases.iter().position(|c| *c == twin) {
            Some(i) => cases.insert(i + 1, bridge),
            None => {
                cases.push(twin);
                cases.push(bridge);
            }
        }
    }
    cases
}

/// The cases of users' controller programs: `external/SYNC/WAIT/iceoryx2` for each sync × wait
/// (`external-N/...` for the N-th program when there are several), after the others, so that
/// they are measured in the same run as ours; flying `model` in the quadrotor's place if given
/// (`external@MODEL/...`).
pub fn with_external(
    mut cases: Vec<Case>,
    programs: &[ExternalCmd],
    model: Option<&str>,
    syncs: &[String],
    waits: &[String],
) -> Vec<Case> {
    for (i, cmd) in programs.iter().enumerate() {
        let law = if programs.len() == 1 {
            "external".to_owned()
        } else {
            format!("external-{}", i + 1)
        };
        for sync in syncs {
            for wait in waits {
                cases.push(Case {
                    law: law.clone(),
                    sync: sync.clone(),
                    wait: wait.clone(),
                    transport: "iceoryx2".into(),
                    controller_cmd: Some(cmd.clone()),
                    model: model.map(str::to_owned),
                });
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

    #[test]
    fn external_programs_get_their_own_cases_named_by_their_place() {
        let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
        let cmd = |l: &str| ExternalCmd {
            line: l.into(),
            program: l.into(),
            args: vec![],
        };
        let one = with_external(vec![], &[cmd("a")], None, &s(&["triggered"]), &s(&["spin"]));
        assert_eq!(one[0].name(), "external/triggered/spin/iceoryx2");
        let two = with_external(
            vec![],
            &[cmd("a"), cmd("b")],
            None,
            &s(&["triggered"]),
            &s(&["spin", "sleep"]),
        );
        let names: Vec<String> = two.iter().map(Case::name).collect();
        assert_eq!(
            names,
            [
                "external-1/triggered/spin/iceoryx2",
                "external-1/triggered/sleep/iceoryx2",
                "external-2/triggered/spin/iceoryx2",
                "external-2/triggered/sleep/iceoryx2"
            ]
        );
        assert_eq!(two[3].controller_cmd.as_ref().unwrap().line, "b");
        let model = with_external(
            vec![],
            &[cmd("a")],
            Some("Pendulum"),
            &s(&["free"]),
            &s(&["spin"]),
        );
        assert_eq!(model[0].name(), "external@Pendulum/free/spin/iceoryx2");
    }

    #[test]
    fn every_bridge_row_has_its_lockstep_twin_on_iceoryx2_once() {
        let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
        let names = |c: &[Case]| c.iter().map(Case::name).collect::<Vec<_>>();
        let m = with_bridge(
            matrix(&s(&["lqr"]), &s(&["triggered"]), &s(&["spin"]), &[]),
            "lqr",
            &s(&["spin"]),
        );
        assert_eq!(
            names(&m),
            [
                "lqr/triggered/spin/iceoryx2",
                "lqr/lockstep/spin/iceoryx2",
                "lqr/lockstep/spin/bridge"
            ]
        );
        let m = with_bridge(
            matrix(&s(&["lqr"]), &s(&["lockstep"]), &s(&["sleep", "spin"]), &[]),
            "lqr",
            &s(&["sleep", "spin"]),
        );
        assert_eq!(
            names(&m),
            [
                "lqr/lockstep/sleep/iceoryx2",
                "lqr/lockstep/sleep/bridge",
                "lqr/lockstep/spin/iceoryx2",
                "lqr/lockstep/spin/bridge"
            ]
        );
    }
}
