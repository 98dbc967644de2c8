//! A study protocol file (TOML): who is recorded, with which artifacts and options, which
//! blocks (scheme x grid x steps x seed), in which order, with which pause between blocks.
//! The format is documented in docs/DESIGN.md ("Study sessions") and by the commented example
//! `config/session.example.toml`. Unknown keys are refused with the key and its line (serde's
//! `deny_unknown_fields`); a bad value says what it is, where, and what to write instead.

use super::latin;
use super::SessionFileError as E;
use copilot_core::Scheme;
use copilot_env::EnvVariant;
use copilot_protocol::services::RunName;
use serde::Deserialize;
use std::path::{Path, PathBuf};
use toml::Spanned;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileForm {
    session: SessionForm,
    #[serde(default)]
    run: RunForm,
    #[serde(default)]
    block: Vec<Spanned<BlockForm>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SessionForm {
    name: Spanned<String>,
    participant: Spanned<i64>,
    subject: Option<Spanned<i64>>,
    order: Option<Spanned<String>>,
    pause: Option<Spanned<toml::Value>>,
}

/// The `[run]` table: the options of `copilot run` every block shares, by their flag names
/// (`td3_weights` is `--td3-weights`). Paths are relative to the protocol file's folder.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RunForm {
    agents: Option<Spanned<String>>,
    human: Option<Spanned<String>>,
    calibration: Option<PathBuf>,
    eeg: Option<PathBuf>,
    td3_weights: Option<PathBuf>,
    blocker_weights: Option<PathBuf>,
    launch: Option<PathBuf>,
    faults: Option<PathBuf>,
    cache: Option<PathBuf>,
    bin_dir: Option<PathBuf>,
    rate: Option<Spanned<f64>>,
    deadline_us: Option<Spanned<i64>>,
    wait: Option<Spanned<String>>,
    startup_timeout_s: Option<Spanned<i64>>,
    lockstep_timeout_ms: Option<Spanned<i64>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct BlockForm {
    name: Option<Spanned<String>>,
    scheme: Spanned<String>,
    env: Spanned<String>,
    steps: Spanned<i64>,
    seed: Spanned<i64>,
}

/// How the blocks are ordered.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Order {
    /// Row `participant - 1` of the balanced Latin square of the blocks ([`latin`]).
    LatinSquare,
    /// As the file lists them.
    AsListed,
}

impl Order {
    pub fn name(self) -> &'static str {
        match self {
            Order::LatinSquare => "latin-square",
            Order::AsListed => "as-listed",
        }
    }
}

/// The pause between two blocks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pause {
    /// This many seconds (0: none).
    Seconds(u64),
    /// Until the operator presses Enter.
    Enter,
}

/// One block: a run of one scheme on one grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Block {
    /// Its name in the session folder (`<name>.run`) and in the run's name.
    pub name: String,
    /// Its place in the file (1-based): the condition number of the Latin square.
    pub listed: usize,
    pub scheme: Scheme,
    pub env: EnvVariant,
    pub steps: u64,
    pub seed: u64,
}

/// A protocol file, checked.
#[derive(Debug, Clone, PartialEq)]
pub struct Protocol {
    /// The file it was read from (absolute).
    pub path: PathBuf,
    /// The session's name: its folder, and the prefix of its runs' names.
    pub name: String,
    pub participant: u32,
    pub subject: Option<u32>,
    pub order: Order,
    pub pause: Pause,
    /// The `copilot run` options of every block, as command-line words.
    pub run_args: Vec<String>,
    /// The blocks as listed.
    pub blocks: Vec<Block>,
}

/// Line of byte offset `at` in `text` (1-based).
fn line_of(text: &str, at: usize) -> usize {
    text.get(..at).map_or(0, |t| t.matches('\n').count()) + 1
}

/// A block name, a session name: a letter or digit, then letters, digits, `-` and `_`.
fn valid_name(s: &str) -> bool {
    let mut b = s.bytes();
    b.next().is_some_and(|c| c.is_ascii_alphanumeric())
        && b.all(|c| c.is_ascii_alphanumeric() || c == b'-' || c == b'_')
        && s.len() <= 40
}

struct Ctx<'a> {
    path: &'a Path,
    text: &'a str,
}

impl Ctx<'_> {
    fn bad<T>(&self, at: &Spanned<T>, what: String) -> E {
        E::Value {
            path: self.path.to_path_buf(),
            line: line_of(self.text, at.span().start),
            detail: what,
        }
    }

    fn count(&self, v: &Spanned<i64>, key: &str, min: i64) -> Result<u64, E> {
        let n = *v.get_ref();
        if n < min {
            return Err(self.bad(
                v,
                format!("{key} = {n}: must be at least {min} (a whole number)"),
            ));
        }
        u64::try_from(n).map_err(|_| self.bad(v, format!("{key} = {n}: out of range")))
    }

    fn word<'s>(&self, v: &'s Spanned<String>, key: &str, choices: &[&str]) -> Result<&'s str, E> {
        let s = v.get_ref().as_str();
        if choices.contains(&s) {
            Ok(s)
        } else {
            Err(self.bad(
                v,
                format!("{key} = \"{s}\": choose one of {}", choices.join(", ")),
            ))
        }
    }
}

impl Protocol {
    /// Read and check the protocol file at `path`.
    pub fn load(path: &Path) -> Result<Protocol, E> {
        let text = copilot_protocol::artifact::read_text_bounded(
            path,
            copilot_protocol::artifact::MAX_TEXT_BYTES,
        )
        .map_err(|e| E::Read {
            path: path.to_path_buf(),
            detail: e.to_string(),
        })?;
        let abs = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
        Protocol::parse(&text, &abs)
    }

    /// Check the text of a protocol file read from `path` (relative paths in it are taken from
    /// `path`'s folder).
    pub fn parse(text: &str, path: &Path) -> Result<Protocol, E> {
        let f: FileForm = toml::from_str(text).map_err(|e| E::Toml {
            path: path.to_path_buf(),
            detail: e.to_string(),
        })?;
        let c = Ctx { path, text };
        let s = &f.session;
        let name = s.name.get_ref().clone();
        if !valid_name(&name) {
            return Err(c.bad(&s.name, format!("name = \"{name}\": a session name is 1 to 40 letters, digits, '-' or '_', starting with a letter or a digit (it names the session folder and its runs)")));
        }
        let participant = c.count(&s.participant, "participant", 1)?;
        let participant = u32::try_from(participant).map_err(|_| {
            c.bad(
                &s.participant,
                format!("participant = {participant}: out of range"),
            )
        })?;
        let subject = match &s.subject {
            None => None,
            Some(v) => Some(
                u32::try_from(c.count(v, "subject", 1)?)
                    .map_err(|_| c.bad(v, "subject: out of range".into()))?,
            ),
        };
        let order = match &s.order {
            None => Order::LatinSquare,
            Some(v) => match c.word(v, "order", &["latin-square", "as-listed"])? {
                "as-listed" => Order::AsListed,
                _ => Order::LatinSquare,
            },
        };
        let pause = match &s.pause {
            None => Pause::Seconds(0),
            Some(v) => c.pause(v)?,
        };
        let base = path.parent().unwrap_or(Path::new("."));
        let run_args = c.run_args(&f.run, base, subject)?;
        let mut blocks = Vec::new();
        for (i, b) in f.block.iter().enumerate() {
            let block = c.block(b, i + 1)?;
            // Said at the block's name, or its first key.
            let at = |detail: String| match &b.get_ref().name {
                Some(n) => c.bad(n, detail),
                None => c.bad(&b.get_ref().scheme, detail),
            };
            if blocks.iter().any(|o: &Block| o.name == block.name) {
                return Err(at(format!(
                    "block \"{}\" is named twice: give each [[block]] its own name",
                    block.name
                )));
            }
            RunName::new(&format!("{name}-{}", block.name)).map_err(|e| {
                at(format!(
                    "the run name {name}-{}: {e}; shorten the session or the block name",
                    block.name
                ))
            })?;
            blocks.push(block);
        }
        if blocks.is_empty() {
            return Err(E::NoBlocks {
                path: path.to_path_buf(),
            });
        }
        Ok(Protocol {
            path: path.to_path_buf(),
            name,
            participant,
            subject,
            order,
            pause,
            run_args,
            blocks,
        })
    }

    /// The blocks in the order this participant runs them.
    pub fn ordered(&self) -> Vec<&Block> {
        let idx: Vec<usize> = match self.order {
            Order::AsListed => (0..self.blocks.len()).collect(),
            Order::LatinSquare => latin::order_of(self.blocks.len(), self.participant),
        };
        idx.into_iter().filter_map(|i| self.blocks.get(i)).collect()
    }

    /// The run name of a block: `<session>-<block>` (checked when the file was read).
    pub fn run_name(&self, b: &Block) -> Result<RunName, E> {
        RunName::new(&format!("{}-{}", self.name, b.name)).map_err(|e| E::Value {
            path: self.path.clone(),
            line: 0,
            detail: e.to_string(),
        })
    }
}

impl Ctx<'_> {
    fn pause(&self, v: &Spanned<toml::Value>) -> Result<Pause, E> {
        match v.get_ref() {
            toml::Value::Integer(n) if *n >= 0 => Ok(Pause::Seconds(*n as u64)),
            toml::Value::String(s) if s == "enter" => Ok(Pause::Enter),
            other => Err(self.bad(
                v,
                format!("pause = {other}: give the seconds between blocks (a whole number, 0 for none) or \"enter\" (wait until Enter is pressed)"),
            )),
        }
    }

    fn block(&self, b: &Spanned<BlockForm>, listed: usize) -> Result<Block, E> {
        let f = b.get_ref();
        let name = match &f.name {
            None => format!("b{listed}"),
            Some(n) if valid_name(n.get_ref()) => n.get_ref().clone(),
            Some(n) => {
                return Err(self.bad(n, format!("name = \"{}\": a block name is 1 to 40 letters, digits, '-' or '_', starting with a letter or a digit (it names the block's run file)", n.get_ref())))
            }
        };
        let scheme: Scheme = f.scheme.get_ref().parse().map_err(|e| {
            self.bad(
                &f.scheme,
                format!("scheme = \"{}\": {e}", f.scheme.get_ref()),
            )
        })?;
        let env: EnvVariant = f
            .env
            .get_ref()
            .parse()
            .map_err(|e| self.bad(&f.env, format!("env = \"{}\": {e}", f.env.get_ref())))?;
        let steps = self.count(&f.steps, "steps", 1)?;
        let seed = self.count(&f.seed, "seed", 0)?;
        Ok(Block {
            name,
            listed,
            scheme,
            env,
            steps,
            seed,
        })
    }

    /// The `[run]` table as `copilot run` words (paths made absolute from `base`).
    fn run_args(&self, r: &RunForm, base: &Path, subject: Option<u32>) -> Result<Vec<String>, E> {
        let mut out = Vec::new();
        let mut push = |flag: &str, v: String| {
            out.push(format!("--{flag}"));
            out.push(v);
        };
        if let Some(n) = subject {
            push("subject", n.to_string());
        }
        if let Some(v) = &r.agents {
            push(
                "agents",
                self.word(v, "agents", &["trained", "stand-in"])?.into(),
            );
        }
        if let Some(v) = &r.human {
            push(
                "human",
                self.word(v, "human", &["replay", "online"])?.into(),
            );
        }
        if let Some(v) = &r.wait {
            push(
                "wait",
                self.word(v, "wait", &["event", "spin", "hybrid"])?.into(),
            );
        }
        for (flag, p) in [
            ("calibration", &r.calibration),
            ("eeg", &r.eeg),
            ("td3-weights", &r.td3_weights),
            ("blocker-weights", &r.blocker_weights),
            ("launch", &r.launch),
            ("faults", &r.faults),
            ("cache", &r.cache),
            ("bin-dir", &r.bin_dir),
        ] {
            if let Some(p) = p {
                let p = if p.is_absolute() {
                    p.clone()
                } else {
                    base.join(p)
                };
                push(flag, p.display().to_string());
            }
        }
        if let Some(v) = &r.rate {
            let hz = *v.get_ref();
            crate::pacing::check_rate(hz).map_err(|e| self.bad(v, format!("rate = {hz}: {e}")))?;
            push("rate", hz.to_string());
        }
        for (flag, v, min) in [
            ("deadline-us", &r.deadline_us, 1),
            ("startup-timeout-s", &r.startup_timeout_s, 1),
            ("lockstep-timeout-ms", &r.lockstep_timeout_ms, 1),
        ] {
            if let Some(v) = v {
                push(
                    flag,
                    self.count(v, &flag.replace('-', "_"), min)?.to_string(),
                );
            }
        }
        Ok(out)
    }
}

impl Block {
    /// The block's own `copilot run` words.
    pub fn run_args(&self) -> Vec<String> {
        vec![
            "--scheme".into(),
            self.scheme.name().into(),
            "--env".into(),
            self.env.name().into(),
            "--steps".into(),
            self.steps.to_string(),
            "--seed".into(),
            self.seed.to_string(),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"
[session]
name = "p03-day1"
participant = 3
pause = 0

[run]
agents = "stand-in"
rate = 200.0
faults = "faults.toml"

[[block]]
scheme = "co-fb"
env = "invisible"
steps = 100
seed = 1

[[block]]
name = "nb"
scheme = "co-nb"
env = "visible"
steps = 50
seed = 2

[[block]]
scheme = "td3"
env = "visible"
steps = 50
seed = 3
"#;

    fn parse(text: &str) -> Result<Protocol, String> {
        Protocol::parse(text, Path::new("/study/p03.toml")).map_err(|e| e.to_string())
    }

    #[test]
    fn the_shipped_example_is_a_valid_protocol() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/session.example.toml");
        let p = Protocol::load(&path).unwrap();
        assert_eq!(p.blocks.len(), 4);
        assert_eq!(p.ordered().len(), 4);
    }

    #[test]
    fn a_good_file_gives_its_blocks_options_and_order() {
        let p = parse(GOOD).unwrap();
        assert_eq!((p.name.as_str(), p.participant), ("p03-day1", 3));
        assert_eq!(p.pause, Pause::Seconds(0));
        assert_eq!(p.order, Order::LatinSquare);
        let names: Vec<&str> = p.blocks.iter().map(|b| b.name.as_str()).collect();
        assert_eq!(names, ["b1", "nb", "b3"]);
        assert_eq!(p.blocks[1].scheme, Scheme::CoNb);
        assert_eq!(p.blocks[1].env, EnvVariant::Visible);
        // Participant 3 of three conditions: row 2 of the square (reversed: an odd row).
        let order: Vec<usize> = p.ordered().iter().map(|b| b.listed - 1).collect();
        assert_eq!(order, latin::order_of(3, 3));
        assert!(p
            .run_args
            .windows(2)
            .any(|w| w == ["--faults", "/study/faults.toml"]));
        assert!(p.run_args.windows(2).any(|w| w == ["--agents", "stand-in"]));
        let p =
            parse(&GOOD.replace("pause = 0", "pause = \"enter\"\norder = \"as-listed\"")).unwrap();
        assert_eq!(p.pause, Pause::Enter);
        assert_eq!(p.ordered()[0].name, "b1");
    }

    /// The line of `from` in GOOD, plus `down`.
    fn line(from: &str, down: usize) -> String {
        let at = GOOD.find(from).unwrap();
        format!("line {}", line_of(GOOD, at) + down)
    }

    #[test]
    fn unknown_keys_are_refused_with_the_key_and_the_line() {
        let e = parse(&GOOD.replace("seed = 2", "seed = 2\nsteeps = 4")).unwrap_err();
        assert!(
            e.contains("steeps") && e.contains(&line("seed = 2", 1)),
            "{e}"
        );
        let e = parse(&GOOD.replace("[run]", "[run]\nratee = 3")).unwrap_err();
        assert!(e.contains("ratee") && e.contains(&line("[run]", 1)), "{e}");
        let e = parse(&format!("{GOOD}\n[extra]\n")).unwrap_err();
        assert!(e.contains("extra"), "{e}");
    }

    #[test]
    fn bad_values_say_what_where_and_how_to_fix_them() {
        let cases = [
            ("scheme = \"co-nb\"", "scheme = \"cofb\"", 0, "cofb"),
            ("env = \"visible\"", "env = \"fog\"", 0, "fog"),
            ("steps = 100", "steps = 0", 0, "at least 1"),
            ("seed = 3", "seed = -3", 0, "at least 0"),
            ("participant = 3", "participant = 0", 0, "at least 1"),
            ("pause = 0", "pause = \"later\"", 0, "\"enter\""),
            (
                "pause = 0",
                "pause = 0\norder = \"random\"",
                1,
                "latin-square, as-listed",
            ),
            (
                "agents = \"stand-in\"",
                "agents = \"smart\"",
                0,
                "trained, stand-in",
            ),
            ("rate = 200.0", "rate = -5.0", 0, "must be positive"),
            ("name = \"p03-day1\"", "name = \"../x\"", 0, "session name"),
            ("name = \"nb\"", "name = \"b1\"", 0, "named twice"),
        ];
        for (from, to, down, what) in cases {
            let e = parse(&GOOD.replacen(from, to, 1)).unwrap_err();
            let want = line(from, down);
            assert!(
                e.contains(&want) && e.contains(what),
                "{to}: {e} (want {want})"
            );
            assert!(e.contains("/study/p03.toml"), "{e}");
        }
        let e = parse("[session]\nname = \"x\"\nparticipant = 1\n").unwrap_err();
        assert!(e.contains("no [[block]]"), "{e}");
        let e = parse(&GOOD.replace("steps = 100\n", "")).unwrap_err();
        assert!(e.contains("steps"), "{e}");
    }
}
