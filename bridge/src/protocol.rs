//! The lockstep messages and their fixed little-endian layout, protocol version 4
//! (docs/PROTOCOL.md is the specification; this is its one implementation).
//!
//! Header (32 bytes): magic "QH", version u8, kind u8, trial u32, step u64, time_ns u64,
//! nonce u64 (a Hello: the controller's nonce; every later message: the run key, [`run_key`]
//! of both sides' nonces). The plant tells the run: after the Hellos it sends its [`Plan`]
//! (trials, the stop rule, the start state and its limits), answers each ReferenceRequest with
//! a Reference chunk (the reference of up to 3 steps), answers each TrialRequest with the
//! TrialStart it really starts from, sends the States, judges each trial in its TrialEnd, and
//! ends the run with Shutdown (the controller may end it early the same way); the controller
//! sends Commands. Each 16 f64 are the plant's output record (`PlantOutputs::to_array` order);
//! each 15 f64 of a Reference are `Reference::to_array`'s. Decoding checks every byte count, the
//! magic, the version, the kind, the role, the UTF-8 and that every number is finite.
//! docs/PROTOCOL.md gives each payload.

use quadhil_controller::trajectory::Reference;
use quadrotor::outputs::PlantOutputs;

pub const VERSION: u8 = 4;
const MAGIC: [u8; 2] = *b"QH";
pub const HEADER: usize = 32;
const STATE_LEN: usize = PlantOutputs::LEN;
pub const COMMAND_LEN: usize = 4;
pub const MAX_REASON: usize = 400;
/// The longest message (an Error with the longest reason): transports size their buffers by it.
pub const MAX_MESSAGE: usize = HEADER + 3 + MAX_REASON;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    Plant = 1,
    Controller = 2,
}

/// What a Hello says of the run: the scenario's digest and its trial timing. A controller that
/// does not know the scenario (one not built with our crates) sends zeros; the plant answers
/// with its own, so the controller learns the step and the trial length from it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct RunTerms {
    pub digest: [u8; 32],
    /// Step length [ns] (0: any).
    pub step_ns: u64,
    /// Steps per trial (0: any).
    pub steps: u64,
}

impl RunTerms {
    fn steps_ns_and_steps(&self) -> [u8; 16] {
        let mut b = [0u8; 16];
        b[..8].copy_from_slice(&self.step_ns.to_le_bytes());
        b[8..].copy_from_slice(&self.steps.to_le_bytes());
        b
    }

    /// Whether this side takes any scenario (a foreign controller's zero digest).
    pub fn any_scenario(&self) -> bool {
        self.digest == [0; 32]
    }
}

/// The oldest protocol version whose header and Error message are laid out as this one's. From
/// version 3 on both are frozen: whatever else a later version changes, a refusal (an Error)
/// sent in the peer's own version reaches a peer of any version since this one.
pub const FROZEN_SINCE: u8 = 3;

/// Message kinds on the wire.
pub const KIND_HELLO: u8 = 1;
pub const KIND_ERROR: u8 = 7;

/// The header of bytes that start as a message of any version since [`FROZEN_SINCE`] (magic
/// and a whole header), whatever follows: what a refusal needs to answer a peer of another
/// version, or to tell a malformed message of the run from a stranger's.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Header {
    pub version: u8,
    pub kind: u8,
    pub trial: u32,
    pub step: u64,
    pub time_ns: u64,
    pub nonce: u64,
}

/// The little-endian u64 at `i` (the caller has checked the length).
fn u64_at(bytes: &[u8], i: usize) -> u64 {
    let mut b = [0u8; 8];
    b.copy_from_slice(&bytes[i..i + 8]);
    u64::from_le_bytes(b)
}

impl Header {
    /// The one reading of a header's fields (`Message::decode` uses it too).
    pub fn peek(bytes: &[u8]) -> Option<Header> {
        if bytes.len() < HEADER || bytes[..2] != MAGIC || bytes[2] < FROZEN_SINCE {
            return None;
        }
        Some(Header {
            version: bytes[2],
            kind: bytes[3],
            trial: u32::from_le_bytes([bytes[4], bytes[5], bytes[6], bytes[7]]),
            step: u64_at(bytes, 8),
            time_ns: u64_at(bytes, 16),
            nonce: u64_at(bytes, 24),
        })
    }
}

/// Payload bytes of a Hello before its name.
const HELLO_LEN: usize = 1 + 32 + 8 + 8 + 8;
/// The longest name a Hello carries (who sends it, and its version).
pub const MAX_NAME: usize = 64;
/// Steps of reference in one Reference message (the longest is 393 bytes: every message fits
/// the 435 bytes of the longest Error, so one buffer size serves every transport).
pub const REFERENCE_CHUNK: usize = 3;
/// Payload bytes of a Plan and of a TrialEnd, and of a TrialRequest's trim.
const PLAN_LEN: usize = 4 + 4 + 8 + 8 + STATE_LEN * 8 + 3 * 8;
const TRIAL_END_LEN: usize = 8 * 8 + 2;
const TRIM_LEN: usize = 9;

/// What the plant tells the controller after the Hellos: the run it will fly. Every trial
/// starts from `start` (the reference's start, level, hovering) except for the attitude, body
/// rates and rotor speeds a TrialRequest may ask for within `limits`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plan {
    /// Trials of the run in all (the scenario's iterations).
    pub trials: u32,
    /// The first trial of this run (a resumed run: the trials the plant already has).
    pub first_trial: u32,
    /// The stop rule: the run ends after the first trial whose max position error is at most
    /// this [m] (0: none; all `trials` are flown).
    pub epsilon: f64,
    /// Rows of reference: one per step of a trial and the final sample (steps + 1).
    pub reference_rows: u64,
    pub start: PlantOutputs,
    pub limits: StartLimits,
}

/// The trim a TrialRequest may ask for, each within these (magnitudes).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StartLimits {
    /// Roll and pitch [rad].
    pub tilt: f64,
    /// Body rates p, q, r [rad/s].
    pub rate: f64,
    /// Rotor speeds, from 0 [rad/s].
    pub rotor_speed: f64,
}

/// A controller's request for the start of a trial: roll and pitch [rad], body rates p, q, r
/// [rad/s], rotor speeds w1..w4 [rad/s]; the plan's start keeps its position, velocity and yaw.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Trim(pub [f64; TRIM_LEN]);

impl Trim {
    /// What of `state` a trim can set.
    pub fn of(state: &PlantOutputs) -> Trim {
        let [phi, theta, _] = state.attitude;
        let [p, q, r] = state.body_rates;
        let [w1, w2, w3, w4] = state.rotor_speed;
        Trim([phi, theta, p, q, r, w1, w2, w3, w4])
    }

    /// `start` with this trim applied, or why it is out of `limits` (the field, its value and the bound).
    pub fn apply(&self, start: &PlantOutputs, limits: &StartLimits) -> Result<PlantOutputs, String> {
        const NAMES: [&str; TRIM_LEN] = ["phi", "theta", "p", "q", "r", "w1", "w2", "w3", "w4"];
        for (i, v) in self.0.iter().enumerate() {
            let (ok, bound) = match i {
                0 | 1 => (v.abs() <= limits.tilt, format!("|{}| <= {} rad", NAMES[i], limits.tilt)),
                2..=4 => (v.abs() <= limits.rate, format!("|{}| <= {} rad/s", NAMES[i], limits.rate)),
                _ => ((0.0..=limits.rotor_speed).contains(v), format!("0 <= {} <= {} rad/s", NAMES[i], limits.rotor_speed)),
            };
            if !ok {
                return Err(format!("the trim's {} = {v} is out of the plan's limits ({bound})", NAMES[i]));
            }
        }
        let t = &self.0;
        let mut s = *start;
        s.attitude = [t[0], t[1], start.attitude[2]];
        s.body_rates = [t[2], t[3], t[4]];
        s.rotor_speed = [t[5], t[6], t[7], t[8]];
        Ok(s)
    }
}

/// The plant's judgement of a trial (TrialEnd): max |e| and RMS e of x, y, z [m] and yaw
/// [rad] against the reference, the run's verdict were it to end now, and whether another
/// trial follows (if not, the plant's Shutdown does).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Judgement {
    pub max_abs: [f64; 4],
    pub rms: [f64; 4],
    pub so_far: SoFar,
    pub another: bool,
}

pub use quadhil_sim::evaluate::SoFar;

/// `text` cut to at most `max` bytes, at a character boundary.
fn cut(text: &str, max: usize) -> &str {
    let mut end = text.len().min(max);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    &text[..end]
}

/// The key every message after the Hellos carries: both sides' fresh nonces hashed together
/// (the first 8 bytes of SHA-256("quadhil run key" || controller LE || plant LE), little-endian;
/// never 0). Neither side alone decides it, so messages recorded from one run are foreign to
/// any other: a replayed controller cannot fly a new plant, a replayed plant cannot answer a
/// new controller.
pub fn run_key(controller: u64, plant: u64) -> u64 {
    use sha2::{Digest, Sha256};
    let mut h = Sha256::new();
    h.update(b"quadhil run key");
    h.update(controller.to_le_bytes());
    h.update(plant.to_le_bytes());
    let d = h.finalize();
    let mut b = [0u8; 8];
    b.copy_from_slice(&d[..8]);
    u64::from_le_bytes(b).max(1)
}

#[derive(Clone, Debug, PartialEq)]
pub enum Message {
    /// The controller's (under its own nonce) or the plant's answer (under the controller's):
    /// `nonce` is the sender's own, fresh for this run.
    Hello {
        role: Role,
        terms: RunTerms,
        nonce: u64,
        /// Who says Hello and its version ("quadhil plant-node 0.1.0"), at most 64 bytes.
        name: String,
    },
    /// The plant: where trial `trial` really starts (its answer to the TrialRequest).
    TrialStart {
        trial: u32,
        initial: PlantOutputs,
    },
    /// The plant's sample at `step`: its true `outputs` and what its sensors `measured`.
    State {
        trial: u32,
        step: u64,
        time_ns: u64,
        outputs: PlantOutputs,
        measured: PlantOutputs,
    },
    Command {
        trial: u32,
        step: u64,
        rotor_speed: [f64; COMMAND_LEN],
    },
    /// The plant: the trial is over, and its judgement.
    TrialEnd {
        trial: u32,
        judgement: Judgement,
    },
    /// The run is over: the side that ends it says so first, the other answers the same.
    Shutdown,
    /// The sender stops: `code` is its exit code (quadhil_sim::exit), `reason` says why.
    Error {
        trial: u32,
        step: u64,
        code: u8,
        reason: String,
    },
    /// The plant, after its Hello: the run it will fly.
    Plan(Plan),
    /// The plant: the reference of steps `step`.. (1 to 3 rows), the answer to a ReferenceRequest.
    Reference {
        step: u64,
        rows: Vec<Reference>,
    },
    /// The controller: the reference from `step` on, please.
    ReferenceRequest {
        step: u64,
    },
    /// The controller is ready for trial `trial`, starting in the plan's start with `trim`
    /// (None: the plan's start as it is).
    TrialRequest {
        trial: u32,
        trim: Option<Trim>,
    },
}

/// Why bytes are not a message of this protocol (each with what it found).
#[derive(Clone, Debug, PartialEq)]
pub enum DecodeError {
    /// Fewer bytes than a header.
    Short { len: usize },
    /// Not our magic: not a quadhil message at all.
    Magic([u8; 2]),
    /// A message of another protocol version.
    Version { theirs: u8 },
    /// The payload's length is not the message kind's.
    Payload { what: &'static str, need: usize, got: usize },
    /// A Hello's role byte is neither plant nor controller.
    Role(u8),
    /// A float of the payload is NaN or infinite.
    NotFinite { what: &'static str, index: usize, value: f64 },
    /// An Error message's reason is too long or not UTF-8.
    Reason(String),
    /// An unknown message kind.
    Kind(u8),
    /// A byte of the payload that must be one of a few values is not (a flag, a verdict, a count).
    Field { what: &'static str, value: u64 },
}

impl std::fmt::Display for DecodeError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            DecodeError::Short { len } => write!(f, "message of {len} bytes is shorter than the {HEADER}-byte header"),
            DecodeError::Magic([a, b]) => write!(f, "bad magic {a:02x}{b:02x}: not a quadhil message"),
            DecodeError::Version { theirs } => write!(f, "protocol version {theirs} but this node speaks {VERSION} (docs/PROTOCOL.md): update one of the two"),
            DecodeError::Payload { what, need, got } => write!(f, "{what} needs {need} payload bytes, got {got}"),
            DecodeError::Role(r) => write!(f, "Hello with unknown role {r}"),
            DecodeError::NotFinite { what, index, value } => write!(f, "{what} value {index} is not finite ({value})"),
            DecodeError::Reason(e) => write!(f, "Error reason {e}"),
            DecodeError::Kind(k) => write!(f, "unknown message kind {k}"),
            DecodeError::Field { what, value } => write!(f, "{what} of {value} is not allowed"),
        }
    }
}

impl std::error::Error for DecodeError {}

/// A message with the run's nonce it travelled under.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    pub nonce: u64,
    pub message: Message,
}

impl Message {
    fn kind(&self) -> u8 {
        match self {
            Message::Hello { .. } => KIND_HELLO,
            Message::TrialStart { .. } => 2,
            Message::State { .. } => 3,
            Message::Command { .. } => 4,
            Message::TrialEnd { .. } => 5,
            Message::Shutdown => 6,
            Message::Error { .. } => KIND_ERROR,
            Message::Plan(_) => 8,
            Message::Reference { .. } => 9,
            Message::ReferenceRequest { .. } => 10,
            Message::TrialRequest { .. } => 11,
        }
    }

    pub fn name(&self) -> &'static str {
        match self {
            Message::Hello { .. } => "Hello",
            Message::TrialStart { .. } => "TrialStart",
            Message::State { .. } => "State",
            Message::Command { .. } => "Command",
            Message::TrialEnd { .. } => "TrialEnd",
            Message::Shutdown => "Shutdown",
            Message::Error { .. } => "Error",
            Message::Plan(_) => "Plan",
            Message::Reference { .. } => "Reference",
            Message::ReferenceRequest { .. } => "ReferenceRequest",
            Message::TrialRequest { .. } => "TrialRequest",
        }
    }

    /// (trial, step) where the message stands in the run.
    pub fn position(&self) -> (u32, u64) {
        match self {
            Message::State { trial, step, .. } | Message::Command { trial, step, .. } | Message::Error { trial, step, .. } => (*trial, *step),
            Message::TrialStart { trial, .. } | Message::TrialEnd { trial, .. } | Message::TrialRequest { trial, .. } => (*trial, 0),
            Message::Reference { step, .. } | Message::ReferenceRequest { step } => (0, *step),
            Message::Hello { .. } | Message::Shutdown | Message::Plan(_) => (0, 0),
        }
    }

    pub fn encode(&self, nonce: u64) -> Vec<u8> {
        let (trial, step, time_ns) = match self {
            Message::State { trial, step, time_ns, .. } => (*trial, *step, *time_ns),
            other => {
                let (trial, step) = other.position();
                (trial, step, 0)
            }
        };
        let mut out = Vec::with_capacity(MAX_MESSAGE);
        out.extend_from_slice(&MAGIC);
        out.push(VERSION);
        out.push(self.kind());
        out.extend_from_slice(&trial.to_le_bytes());
        out.extend_from_slice(&step.to_le_bytes());
        out.extend_from_slice(&time_ns.to_le_bytes());
        out.extend_from_slice(&nonce.to_le_bytes());
        let floats = |out: &mut Vec<u8>, v: &[f64]| v.iter().for_each(|x| out.extend_from_slice(&x.to_le_bytes()));
        match self {
            Message::Hello { role, terms, nonce, name } => {
                out.push(*role as u8);
                out.extend_from_slice(&terms.digest);
                out.extend_from_slice(&terms.steps_ns_and_steps());
                out.extend_from_slice(&nonce.to_le_bytes());
                let name = cut(name, MAX_NAME);
                out.push(name.len() as u8);
                out.extend_from_slice(name.as_bytes());
            }
            Message::TrialStart { initial, .. } => floats(&mut out, &initial.to_array()),
            Message::State { outputs, measured, .. } => {
                floats(&mut out, &outputs.to_array());
                floats(&mut out, &measured.to_array());
            }
            Message::Command { rotor_speed, .. } => floats(&mut out, rotor_speed),
            Message::Error { code, reason, .. } => {
                let r = cut(reason, MAX_REASON).as_bytes();
                out.push(*code);
                out.extend_from_slice(&(r.len() as u16).to_le_bytes());
                out.extend_from_slice(r);
            }
            Message::TrialEnd { judgement, .. } => {
                floats(&mut out, &judgement.max_abs);
                floats(&mut out, &judgement.rms);
                out.push(judgement.so_far as u8);
                out.push(u8::from(judgement.another));
            }
            Message::Plan(plan) => {
                out.extend_from_slice(&plan.trials.to_le_bytes());
                out.extend_from_slice(&plan.first_trial.to_le_bytes());
                floats(&mut out, &[plan.epsilon]);
                out.extend_from_slice(&plan.reference_rows.to_le_bytes());
                floats(&mut out, &plan.start.to_array());
                floats(&mut out, &[plan.limits.tilt, plan.limits.rate, plan.limits.rotor_speed]);
            }
            Message::Reference { rows, .. } => {
                out.push(rows.len() as u8);
                for r in rows.iter().take(REFERENCE_CHUNK) {
                    floats(&mut out, &r.to_array());
                }
            }
            Message::TrialRequest { trim: Some(t), .. } => floats(&mut out, &t.0),
            Message::TrialRequest { trim: None, .. } | Message::ReferenceRequest { .. } | Message::Shutdown => {}
        }
        out
    }

    /// An Error in protocol `version` (any since [`FROZEN_SINCE`]: the layout is the same), for
    /// a peer that speaks another version than ours; every other message in ours.
    pub fn encode_for(&self, nonce: u64, version: u8) -> Vec<u8> {
        let mut out = self.encode(nonce);
        if matches!(self, Message::Error { .. }) && version >= FROZEN_SINCE {
            out[2] = version;
        }
        out
    }

    /// An Error of any version since [`FROZEN_SINCE`] (its version, and the Error as ours):
    /// a peer of another version says why it refuses us in a layout we can read.
    pub fn decode_error_of_any_version(bytes: &[u8]) -> Option<(u8, Frame)> {
        let header = Header::peek(bytes)?;
        // Longer than any Error: not one (and a stranger's 10 MB frame is not copied).
        if header.kind != KIND_ERROR || bytes.len() > MAX_MESSAGE {
            return None;
        }
        let mut ours = bytes.to_vec();
        ours[2] = VERSION;
        Message::decode(&ours).ok().map(|frame| (header.version, frame))
    }

    pub fn decode(bytes: &[u8]) -> Result<Frame, DecodeError> {
        if bytes.len() < 3 {
            return Err(DecodeError::Short { len: bytes.len() });
        }
        if bytes[..2] != MAGIC {
            return Err(DecodeError::Magic([bytes[0], bytes[1]]));
        }
        // The version before the length: a peer of another version gets a message that says so.
        if bytes[2] != VERSION {
            return Err(DecodeError::Version { theirs: bytes[2] });
        }
        if bytes.len() < HEADER {
            return Err(DecodeError::Short { len: bytes.len() });
        }
        // Magic, version and length are checked: the header is there.
        let Some(Header { kind, trial, step, time_ns, nonce, .. }) = Header::peek(bytes) else {
            return Err(DecodeError::Short { len: bytes.len() });
        };
        let u64_at = |i: usize| u64_at(bytes, i);
        let body = &bytes[HEADER..];
        let want = |need: usize, what: &'static str| if body.len() == need { Ok(()) } else { Err(DecodeError::Payload { what, need, got: body.len() }) };
        fn floats<const N: usize>(body: &[u8], what: &'static str) -> Result<[f64; N], DecodeError> {
            let mut v = [0.0; N];
            for (index, x) in v.iter_mut().enumerate() {
                let mut b = [0u8; 8];
                b.copy_from_slice(&body[index * 8..index * 8 + 8]);
                *x = f64::from_le_bytes(b);
                if !x.is_finite() {
                    return Err(DecodeError::NotFinite { what, index, value: *x });
                }
            }
            Ok(v)
        }
        let message = match kind {
            KIND_HELLO => {
                let n = body.get(HELLO_LEN).map_or(0, |&n| usize::from(n));
                want(HELLO_LEN + 1 + n, "Hello")?;
                let role = match body[0] {
                    1 => Role::Plant,
                    2 => Role::Controller,
                    r => return Err(DecodeError::Role(r)),
                };
                if n > MAX_NAME {
                    return Err(DecodeError::Field { what: "a Hello's name length", value: n as u64 });
                }
                let mut digest = [0u8; 32];
                digest.copy_from_slice(&body[1..33]);
                let terms = RunTerms { digest, step_ns: u64_at(HEADER + 33), steps: u64_at(HEADER + 41) };
                let name = std::str::from_utf8(&body[HELLO_LEN + 1..])
                    .map_err(|_| DecodeError::Field { what: "a Hello's name (not UTF-8), length", value: n as u64 })?;
                Message::Hello { role, terms, nonce: u64_at(HEADER + 49), name: crate::text::printable(name).into_owned() }
            }
            2 => {
                want(STATE_LEN * 8, "TrialStart")?;
                Message::TrialStart { trial, initial: PlantOutputs::from_array(&floats(body, "TrialStart")?) }
            }
            3 => {
                want(2 * STATE_LEN * 8, "State")?;
                let outputs = PlantOutputs::from_array(&floats(body, "State")?);
                let measured = PlantOutputs::from_array(&floats(&body[STATE_LEN * 8..], "State (measured)")?);
                Message::State { trial, step, time_ns, outputs, measured }
            }
            4 => {
                want(COMMAND_LEN * 8, "Command")?;
                Message::Command { trial, step, rotor_speed: floats(body, "Command")? }
            }
            5 => {
                want(TRIAL_END_LEN, "TrialEnd")?;
                let v: [f64; 8] = floats(body, "TrialEnd")?;
                let so_far = SoFar::from_code(body[64]).ok_or(DecodeError::Field { what: "a TrialEnd's verdict", value: u64::from(body[64]) })?;
                let another = match body[65] {
                    0 => false,
                    1 => true,
                    b => return Err(DecodeError::Field { what: "a TrialEnd's another-trial flag", value: u64::from(b) }),
                };
                let judgement = Judgement { max_abs: [v[0], v[1], v[2], v[3]], rms: [v[4], v[5], v[6], v[7]], so_far, another };
                Message::TrialEnd { trial, judgement }
            }
            6 => want(0, "Shutdown").map(|_| Message::Shutdown)?,
            KIND_ERROR => {
                if body.len() < 3 {
                    return Err(DecodeError::Payload { what: "Error", need: 3, got: body.len() });
                }
                let n = u16::from_le_bytes([body[1], body[2]]) as usize;
                if n > MAX_REASON {
                    return Err(DecodeError::Reason(format!("of {n} bytes exceeds {MAX_REASON}")));
                }
                want(3 + n, "Error")?;
                let reason = std::str::from_utf8(&body[3..]).map_err(|_| DecodeError::Reason("is not UTF-8".into()))?;
                // Whatever a peer says may end up on a terminal: never as escape sequences.
                Message::Error { trial, step, code: body[0], reason: crate::text::printable(reason).into_owned() }
            }
            8 => {
                want(PLAN_LEN, "Plan")?;
                let u32_at = |i: usize| u32::from_le_bytes([body[i], body[i + 1], body[i + 2], body[i + 3]]);
                let [epsilon]: [f64; 1] = floats(&body[8..], "Plan")?;
                let start: [f64; STATE_LEN] = floats(&body[24..], "Plan (start)")?;
                let [tilt, rate, rotor_speed]: [f64; 3] = floats(&body[24 + STATE_LEN * 8..], "Plan (limits)")?;
                Message::Plan(Plan {
                    trials: u32_at(0),
                    first_trial: u32_at(4),
                    epsilon,
                    reference_rows: u64_at(HEADER + 16),
                    start: PlantOutputs::from_array(&start),
                    limits: StartLimits { tilt, rate, rotor_speed },
                })
            }
            9 => {
                let n = body.first().map_or(0, |&n| usize::from(n));
                if n == 0 || n > REFERENCE_CHUNK {
                    return Err(DecodeError::Field { what: "a Reference's row count", value: n as u64 });
                }
                want(1 + n * Reference::LEN * 8, "Reference")?;
                let mut rows = Vec::with_capacity(n);
                for i in 0..n {
                    let at = 1 + i * Reference::LEN * 8;
                    rows.push(Reference::from_array(&floats(&body[at..], "Reference")?));
                }
                Message::Reference { step, rows }
            }
            10 => want(0, "ReferenceRequest").map(|_| Message::ReferenceRequest { step })?,
            11 => {
                let trim = match body.len() {
                    0 => None,
                    _ => {
                        want(TRIM_LEN * 8, "TrialRequest")?;
                        Some(Trim(floats(body, "TrialRequest")?))
                    }
                };
                Message::TrialRequest { trial, trim }
            }
            k => return Err(DecodeError::Kind(k)),
        };
        Ok(Frame { nonce, message })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn all() -> Vec<Message> {
        vec![
            Message::Hello {
                role: Role::Controller,
                terms: RunTerms { digest: [7; 32], step_ns: 1_000_000, steps: 45_000 },
                nonce: 0xdead_beef_0123_4567,
                name: "controller.py 0.4 ✓".into(),
            },
            Message::TrialStart { trial: 3, initial: PlantOutputs::from_array(&std::array::from_fn(|i| i as f64 * 0.5)) },
            Message::State {
                trial: 2,
                step: 44_999,
                time_ns: 44_999_000_000,
                outputs: PlantOutputs::from_array(&std::array::from_fn(|i| -(i as f64))),
                measured: PlantOutputs::from_array(&std::array::from_fn(|i| i as f64 + 0.25)),
            },
            Message::Command { trial: 9, step: 12, rotor_speed: [100.0, 101.5, 99.0, 1e-300] },
            Message::TrialEnd {
                trial: 4,
                judgement: Judgement { max_abs: [1.0, 2.0, 3.0, 0.5], rms: [0.1, 0.2, 0.3, 0.05], so_far: SoFar::Diverging, another: true },
            },
            Message::Plan(Plan {
                trials: 10,
                first_trial: 3,
                epsilon: 1e-3,
                reference_rows: 45_001,
                start: PlantOutputs::from_array(&std::array::from_fn(|i| i as f64)),
                limits: StartLimits { tilt: 0.5, rate: 2.0, rotor_speed: 200.0 },
            }),
            Message::Reference {
                step: 45_000,
                rows: vec![Reference::from_array(&std::array::from_fn(|i| i as f64 * 0.25)), Reference::from_array(&std::array::from_fn(|i| -(i as f64)))],
            },
            Message::ReferenceRequest { step: 3 },
            Message::TrialRequest { trial: 2, trim: None },
            Message::TrialRequest { trial: 2, trim: Some(Trim([0.01, -0.02, 0.0, 0.1, 0.0, 100.0, 101.0, 102.0, 103.0])) },
            Message::Shutdown,
            Message::Error { trial: 1, step: 2, code: 3, reason: "controller silent ✗".into() },
        ]
    }

    #[test]
    fn every_message_round_trips_with_its_nonce() {
        for m in all() {
            let frame = Message::decode(&m.encode(0xdead_beef_0123_4567)).unwrap();
            assert_eq!(frame, Frame { nonce: 0xdead_beef_0123_4567, message: m });
        }
        assert!(all().iter().all(|m| m.encode(1).len() <= MAX_MESSAGE));
        // The longest Reference and Hello fit too.
        let rows = vec![Reference::default(); REFERENCE_CHUNK];
        assert!(Message::Reference { step: 0, rows }.encode(1).len() <= MAX_MESSAGE);
        let hello = Message::Hello { role: Role::Plant, terms: RunTerms::default(), nonce: 1, name: "x".repeat(100) };
        let Message::Hello { name, .. } = Message::decode(&hello.encode(1)).unwrap().message else { panic!("not a Hello") };
        assert_eq!(name.len(), MAX_NAME);
    }

    #[test]
    fn a_trim_out_of_the_limits_is_refused_by_name_and_one_within_sets_only_what_it_may() {
        let limits = StartLimits { tilt: 0.5, rate: 2.0, rotor_speed: 200.0 };
        let start = PlantOutputs::from_array(&std::array::from_fn(|i| i as f64 * 0.01));
        let t = Trim([0.1, -0.2, 0.3, 0.0, -1.0, 100.0, 110.0, 120.0, 130.0]);
        let s = t.apply(&start, &limits).unwrap();
        assert_eq!((s.position, s.velocity, s.attitude[2]), (start.position, start.velocity, start.attitude[2]));
        assert_eq!(Trim::of(&s), t);
        let e = Trim([0.1, 1.55, 0.0, 0.0, 0.0, 100.0, 100.0, 100.0, 100.0]).apply(&start, &limits).unwrap_err();
        assert!(e.contains("theta = 1.55") && e.contains("0.5 rad"), "{e}");
        let e = Trim([0.0, 0.0, 0.0, 0.0, 0.0, 100.0, -1.0, 100.0, 100.0]).apply(&start, &limits).unwrap_err();
        assert!(e.contains("w2 = -1"), "{e}");
    }

    #[test]
    fn a_peers_reason_arrives_without_terminal_escapes() {
        let m = Message::Error { trial: 0, step: 0, code: 1, reason: "\x1b[2J\rdone\u{202e}".into() };
        let Message::Error { reason, .. } = Message::decode(&m.encode(1)).unwrap().message else { panic!("not an Error") };
        assert_eq!(reason, "\\u{1b}[2J\\u{d}done\\u{202e}");
    }

    #[test]
    fn malformed_bytes_are_rejected() {
        let good = Message::Command { trial: 1, step: 2, rotor_speed: [1.0; 4] }.encode(5);
        assert!(Message::decode(&good[..10]).unwrap_err().to_string().contains("shorter"));
        assert!(Message::decode(&good[..good.len() - 1]).unwrap_err().to_string().contains("payload bytes"));
        let mut bad = good.clone();
        bad[0] = b'X';
        assert!(Message::decode(&bad).unwrap_err().to_string().contains("magic"));
        let mut bad = good.clone();
        bad[2] = 2;
        let e = Message::decode(&bad).unwrap_err();
        assert_eq!(e, DecodeError::Version { theirs: 2 });
        assert!(e.to_string().contains(&format!("protocol version 2 but this node speaks {VERSION}")), "{e}");
        // Even a message too short for this version's header names the version.
        assert!(Message::decode(&bad[..24]).unwrap_err().to_string().contains("version 2"));
        let mut bad = good.clone();
        bad[3] = 42;
        assert!(Message::decode(&bad).unwrap_err().to_string().contains("kind"));
        let mut bad = good.clone();
        bad[HEADER..HEADER + 8].copy_from_slice(&f64::NAN.to_le_bytes());
        assert!(Message::decode(&bad).unwrap_err().to_string().contains("not finite"));
        let mut bad = Message::Error { trial: 0, step: 0, code: 1, reason: "ab".into() }.encode(0);
        bad[HEADER + 3] = 0xff;
        assert!(Message::decode(&bad).unwrap_err().to_string().contains("UTF-8"));
    }

    #[test]
    fn a_refusal_reaches_a_peer_of_another_frozen_version() {
        let refusal = Message::Error { trial: 0, step: 0, code: 5, reason: "speaks 3, this plant 4".into() };
        let old = refusal.encode_for(0x77, 3);
        assert_eq!(old[2], 3);
        // A peer of version 3 decodes it with its own (identical) rules; we read it back too.
        assert_eq!(Message::decode(&old).unwrap_err(), DecodeError::Version { theirs: 3 });
        assert_eq!(Message::decode_error_of_any_version(&old), Some((3, Frame { nonce: 0x77, message: refusal.clone() })));
        // Versions before the freeze keep ours: their layout is not known to be the same.
        assert_eq!(refusal.encode_for(0x77, 2)[2], VERSION);
        // Only Errors are re-versioned, and only Errors are read in another version.
        let command = Message::Command { trial: 0, step: 1, rotor_speed: [1.0; 4] };
        assert_eq!(command.encode_for(1, 3), command.encode(1));
        let mut other = command.encode(1);
        other[2] = 5;
        assert_eq!(Message::decode_error_of_any_version(&other), None);
        let h = Header::peek(&other).unwrap();
        assert_eq!((h.version, h.kind, h.step, h.nonce), (5, 4, 1, 1));
        assert_eq!(Header::peek(&other[..HEADER - 1]), None);
    }

    #[test]
    fn long_reasons_are_cut_on_a_char_boundary() {
        let m = Message::Error { trial: 0, step: 0, code: 4, reason: "é".repeat(500) };
        match Message::decode(&m.encode(0)).unwrap().message {
            Message::Error { reason, code, .. } => assert!(code == 4 && reason.len() <= MAX_REASON && reason.chars().all(|c| c == 'é')),
            other => panic!("{other:?}"),
        }
    }
}
