//! `cilo compare`: rows of several reproductions side by side, from their `episodes.csv`.
//!
//! A reproduction's own table compares only the rows of its directory. Rows trained in another
//! directory (another session, machine or setting) can still be compared episode by episode
//! once their `episodes.csv` is kept: this module reads such files, groups their episodes into
//! rows (a row is a label, a task and a method; a label names one source or several whose seeds
//! are pooled), and tables each row's P with the same two-level bootstrap as `results.md`, and
//! CILO's difference from every other row of its task with its interval. A [`SeedFilter`] keeps
//! only some seeds of every source (seed 0 of a three-seed directory against a one-seed one).
//!
//! Every line is checked: the header, each field, episodes numbered 0, 1, ... within a seed,
//! and P against the return. Within a file each task's P must be one affine map of the return
//! (the run's expert and random references); across sources a task's map must agree, so that
//! rows scored against different references are refused rather than compared. The references
//! are checked over every line of a file, the seeds a filter leaves out included.

use std::collections::{BTreeMap, BTreeSet};
use std::ops::RangeInclusive;
use std::path::{Path, PathBuf};

use thiserror::Error;

use super::episodes_file::{AGENT_METHOD, FILE};
use super::intervals::{self, difference_interval, Interval, Verdict};
use crate::algo::eval::{EpisodeSpread, FAILED_BELOW};
use crate::algo::steps::mean_std;

/// The header `episodes.csv` starts with.
pub const HEADER: &str = "task,method,seed,episode,env_seed,return,p";

/// How far a line's P may sit from its file's map of returns to P (absolute).
const P_TOLERANCE: f64 = 1e-9;

/// Why a comparison could not be made. Each variant names the file (and the line) at fault.
#[derive(Debug, Error)]
pub enum CompareError {
    /// No source was given.
    #[error("nothing to compare: give one or more reproduction directories or episodes.csv files")]
    NoSources,
    /// A `LABEL=PATH` argument with an empty label or path.
    #[error("`{arg}`: expected `PATH` or `LABEL=PATH` with a non-empty label and path")]
    BadSource {
        /// The argument as given.
        arg: String,
    },
    /// The file could not be read.
    #[error("{file}: reading the file: {source}")]
    Read {
        /// The file.
        file: String,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The first line is not [`HEADER`].
    #[error("{file}: line 1: expected the header `{HEADER}`, found `{found}`")]
    Header {
        /// The file.
        file: String,
        /// The first line as found.
        found: String,
    },
    /// A line without seven fields.
    #[error("{file}: line {line}: expected 7 comma-separated fields ({HEADER}), found {found}")]
    Fields {
        /// The file.
        file: String,
        /// The line number (1-based).
        line: usize,
        /// How many fields it has.
        found: usize,
    },
    /// A field that does not hold what its column needs.
    #[error("{file}: line {line}: field `{field}`: expected {expected}, found `{found}`")]
    Field {
        /// The file.
        file: String,
        /// The line number (1-based).
        line: usize,
        /// The column.
        field: &'static str,
        /// What the column holds.
        expected: &'static str,
        /// The value as found.
        found: String,
    },
    /// An episode out of order within its seed.
    #[error(
        "{file}: line {line}: field `episode`: expected episode {expected} of {task} {method} seed {seed} \
         (each seed's episodes are numbered 0, 1, ... in order), found {found}"
    )]
    EpisodeOrder {
        /// The file.
        file: String,
        /// The line number (1-based).
        line: usize,
        /// The task.
        task: String,
        /// The method.
        method: String,
        /// The seed.
        seed: u64,
        /// The episode number that should come next.
        expected: usize,
        /// The episode number found.
        found: usize,
    },
    /// A line whose P is not its return under the file's references for the task.
    #[error(
        "{file}: line {line}: field `p`: expected {expected} (the return {ret} under the file's \
         other {task} lines' references), found {found}"
    )]
    PNotOfReturn {
        /// The file.
        file: String,
        /// The line number (1-based).
        line: usize,
        /// The task.
        task: String,
        /// The line's return.
        ret: f64,
        /// The P that the other lines' map gives.
        expected: f64,
        /// The P on the line.
        found: f64,
    },
    /// A file without a single episode.
    #[error("{file}: no episodes after the header")]
    Empty {
        /// The file.
        file: String,
    },
    /// Two sources score one task against different references.
    #[error(
        "{task}: {first} scores it against expert return {first_expert:.3} and random return \
         {first_random:.3}, {second} against {second_expert:.3} and {second_random:.3}; rows \
         scored against different references cannot be compared"
    )]
    References {
        /// The task.
        task: String,
        /// The first file.
        first: String,
        /// Its expert return.
        first_expert: f64,
        /// Its random return.
        first_random: f64,
        /// The other file.
        second: String,
        /// Its expert return.
        second_expert: f64,
        /// Its random return.
        second_random: f64,
    },
    /// A `--seed` item that is not a seed or a non-empty range `A..B`.
    #[error(
        "`--seed {arg}`: item `{item}`: expected a seed S or a range A..B (seeds A to B-1) with \
         A < B, items separated by commas"
    )]
    BadSeed {
        /// The argument as given.
        arg: String,
        /// The item at fault (empty for an empty item).
        item: String,
    },
    /// A `--seed` item that picks no seed of any source.
    #[error("`--seed {item}`: no source holds {what}; the sources hold seeds {present}")]
    SeedAbsent {
        /// The item, trimmed.
        item: String,
        /// What it asked for (`seed 5`, `a seed from 3 to 4`).
        what: String,
        /// The seeds the sources hold.
        present: String,
    },
    /// A label none of whose seeds `--seed` picks: its rows would vanish from the tables.
    #[error("`--seed {filter}` picks none of label `{label}`'s seeds ({present})")]
    LabelWithoutSeeds {
        /// The filter's items, trimmed, joined by commas.
        filter: String,
        /// The label.
        label: String,
        /// The seeds its sources hold.
        present: String,
    },
    /// One row gets the same seed from two sources of its label (or twice from one).
    #[error(
        "row {row}: seed {seed} comes from both {first} and {second}; give the sources \
         different labels to compare them, or the same label to pool different seeds"
    )]
    SeedTwice {
        /// The row: its label, task and method.
        row: String,
        /// The seed.
        seed: u64,
        /// The first file.
        first: String,
        /// The other file.
        second: String,
    },
}

/// One source of episodes: an `episodes.csv` and the label of its rows.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Source {
    /// The label of the rows it gives (sources of one label are pooled).
    pub label: String,
    /// The `episodes.csv` file.
    pub file: PathBuf,
}

impl Source {
    /// Reads `PATH` or `LABEL=PATH`, where PATH is a reproduction's directory or an
    /// `episodes.csv` file. Without a label the path as given labels the rows.
    pub fn parse(arg: &str) -> Result<Source, CompareError> {
        let bad = || CompareError::BadSource {
            arg: arg.to_string(),
        };
        // A path that exists is a path, even with a `=` in it.
        let (label, path) = match arg.split_once('=') {
            Some((l, p)) if !Path::new(arg).exists() => (l.to_string(), p),
            _ => (arg.trim_end_matches('/').to_string(), arg),
        };
        if label.is_empty() || path.is_empty() {
            return Err(bad());
        }
        let path = Path::new(path);
        let file = if path.is_dir() {
            path.join(FILE)
        } else {
            path.to_path_buf()
        };
        Ok(Source { label, file })
    }
}

/// Which seeds of the sources to compare (`cilo compare --seed`): all of them, or those of a
/// list of seeds and half-open ranges.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SeedFilter {
    /// Each item, trimmed, and the seeds it picks; empty for every seed.
    items: Vec<(String, RangeInclusive<u64>)>,
}

impl SeedFilter {
    /// Every seed.
    pub fn all() -> SeedFilter {
        SeedFilter::default()
    }

    /// The seeds of `args`, each a comma-separated list of items, each item a seed `S` or a
    /// range `A..B` (seeds A to B-1, A < B).
    pub fn parse<S: AsRef<str>>(args: &[S]) -> Result<SeedFilter, CompareError> {
        let mut items = Vec::new();
        for arg in args {
            let arg = arg.as_ref();
            for item in arg.split(',') {
                let item = item.trim();
                let bad = || CompareError::BadSeed {
                    arg: arg.to_string(),
                    item: item.to_string(),
                };
                let number = |t: &str| t.trim().parse::<u64>().map_err(|_| bad());
                let range = match item.split_once("..") {
                    Some((a, b)) => {
                        let (a, b) = (number(a)?, number(b)?);
                        if a >= b {
                            return Err(bad());
                        }
                        a..=b - 1
                    }
                    None => {
                        let s = number(item)?;
                        s..=s
                    }
                };
                items.push((item.to_string(), range));
            }
        }
        Ok(SeedFilter { items })
    }

    /// Whether it picks `seed`.
    pub fn contains(&self, seed: u64) -> bool {
        self.items.is_empty() || self.items.iter().any(|(_, r)| r.contains(&seed))
    }

    /// Its items as given (trimmed), joined by commas; empty for every seed.
    pub fn describe(&self) -> String {
        let items: Vec<&str> = self.items.iter().map(|(i, _)| i.as_str()).collect();
        items.join(",")
    }

    /// The first item that picks none of `present`, as the error that says so.
    fn check(&self, present: &BTreeSet<u64>) -> Result<(), CompareError> {
        let Some((item, range)) = self
            .items
            .iter()
            .find(|(_, r)| !present.iter().any(|s| r.contains(s)))
        else {
            return Ok(());
        };
        let what = if range.start() == range.end() {
            format!("seed {}", range.start())
        } else {
            format!("a seed from {} to {}", range.start(), range.end())
        };
        Err(CompareError::SeedAbsent {
            item: item.clone(),
            what,
            present: list(present),
        })
    }
}

/// Seeds as a comma-separated list.
fn list(seeds: &BTreeSet<u64>) -> String {
    seeds
        .iter()
        .map(u64::to_string)
        .collect::<Vec<_>>()
        .join(", ")
}

/// One seed's episodes in a row.
#[derive(Debug, Clone, PartialEq)]
pub struct SeedScores {
    /// The run's seed.
    pub seed: u64,
    /// The file it came from.
    pub file: String,
    /// Each episode's start-state seed (`None` past the 50th).
    pub env_seeds: Vec<Option<u64>>,
    /// Each episode's P.
    pub p: Vec<f64>,
}

impl SeedScores {
    /// The seed's P: the mean over its episodes.
    pub fn p_mean(&self) -> f64 {
        self.p.iter().sum::<f64>() / self.p.len() as f64
    }
}

/// One row of the comparison: a label's seeds of one task and method.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// The label of its sources.
    pub label: String,
    /// The task.
    pub task: String,
    /// The method (`expert-agent` for the agents that recorded the expert sets).
    pub method: String,
    /// Its seeds, in seed order.
    pub seeds: Vec<SeedScores>,
}

impl Row {
    /// Each seed's P in seed order.
    pub fn p_seeds(&self) -> Vec<f64> {
        self.seeds.iter().map(SeedScores::p_mean).collect()
    }

    /// The mean and (population) standard deviation over its seeds' P.
    pub fn p_mean_std(&self) -> (f64, f64) {
        mean_std(&self.p_seeds())
    }

    /// Each seed's episode scores, as the bootstrap takes them.
    pub fn episode_p(&self) -> Vec<Vec<f64>> {
        self.seeds.iter().map(|s| s.p.clone()).collect()
    }

    /// The spread of all its seeds' episodes together.
    pub fn spread(&self) -> EpisodeSpread {
        let all: Vec<f64> = self.seeds.iter().flat_map(|s| s.p.clone()).collect();
        EpisodeSpread::of(&all)
    }
}

/// A task's references as a file's lines imply them: P = (return - random) / (expert - random).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct References {
    /// The expert's return (P 1).
    pub expert: f64,
    /// The random policy's return (P 0).
    pub random: f64,
}

/// One parsed line.
struct Line {
    number: usize,
    task: String,
    method: String,
    seed: u64,
    episode: usize,
    env_seed: Option<u64>,
    ret: f64,
    p: f64,
}

fn field<T: std::str::FromStr>(
    file: &str,
    line: usize,
    name: &'static str,
    expected: &'static str,
    value: &str,
) -> Result<T, CompareError> {
    value.parse::<T>().map_err(|_| CompareError::Field {
        file: file.to_string(),
        line,
        field: name,
        expected,
        found: value.to_string(),
    })
}

fn finite(file: &str, line: usize, name: &'static str, value: &str) -> Result<f64, CompareError> {
    let x: f64 = field(file, line, name, "a finite number", value)?;
    if x.is_finite() {
        Ok(x)
    } else {
        Err(CompareError::Field {
            file: file.to_string(),
            line,
            field: name,
            expected: "a finite number",
            found: value.to_string(),
        })
    }
}

fn parse_line(file: &str, number: usize, text: &str) -> Result<Line, CompareError> {
    let f: Vec<&str> = text.split(',').collect();
    if f.len() != 7 {
        return Err(CompareError::Fields {
            file: file.to_string(),
            line: number,
            found: f.len(),
        });
    }
    let name = |i: usize, column: &'static str| -> Result<String, CompareError> {
        if f[i].is_empty() {
            Err(CompareError::Field {
                file: file.to_string(),
                line: number,
                field: column,
                expected: "a non-empty name",
                found: String::new(),
            })
        } else {
            Ok(f[i].to_string())
        }
    };
    Ok(Line {
        number,
        task: name(0, "task")?,
        method: name(1, "method")?,
        seed: field(file, number, "seed", "a non-negative integer", f[2])?,
        episode: field(file, number, "episode", "a non-negative integer", f[3])?,
        env_seed: if f[4].is_empty() {
            None
        } else {
            Some(field(
                file,
                number,
                "env_seed",
                "a non-negative integer or nothing",
                f[4],
            )?)
        },
        ret: finite(file, number, "return", f[5])?,
        p: finite(file, number, "p", f[6])?,
    })
}

/// The map of returns to P that a task's lines imply, from the two lines whose returns lie
/// furthest apart; `None` when every return is the same (InvertedPendulum at its maximum).
fn implied_references(lines: &[&Line]) -> Option<References> {
    let lo = lines.iter().min_by(|a, b| a.ret.total_cmp(&b.ret))?;
    let hi = lines.iter().max_by(|a, b| a.ret.total_cmp(&b.ret))?;
    if hi.ret - lo.ret <= 1e-9 * hi.ret.abs().max(1.0) || (hi.p - lo.p).abs() < 1e-12 {
        return None;
    }
    let slope = (hi.p - lo.p) / (hi.ret - lo.ret);
    let random = lo.ret - lo.p / slope;
    Some(References {
        expert: random + 1.0 / slope,
        random,
    })
}

/// What one file holds: its rows' seeds, and each task's references where they can be told.
struct FileEpisodes {
    seeds: BTreeMap<(String, String, u64), SeedScores>,
    order: Vec<(String, String, u64)>,
    references: BTreeMap<String, References>,
}

fn read_file(file: &Path) -> Result<FileEpisodes, CompareError> {
    let name = file.display().to_string();
    let text = std::fs::read_to_string(file).map_err(|source| CompareError::Read {
        file: name.clone(),
        source,
    })?;
    let mut lines = text.lines();
    let header = lines.next().unwrap_or("");
    if header.trim_end() != HEADER {
        return Err(CompareError::Header {
            file: name,
            found: header.to_string(),
        });
    }
    let parsed: Vec<Line> = lines
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| parse_line(&name, i + 2, l.trim_end()))
        .collect::<Result<_, _>>()?;
    if parsed.is_empty() {
        return Err(CompareError::Empty { file: name });
    }
    let mut out = FileEpisodes {
        seeds: BTreeMap::new(),
        order: Vec::new(),
        references: BTreeMap::new(),
    };
    for l in &parsed {
        let key = (l.task.clone(), l.method.clone(), l.seed);
        let entry = out.seeds.entry(key.clone()).or_insert_with(|| {
            out.order.push(key);
            SeedScores {
                seed: l.seed,
                file: name.clone(),
                env_seeds: Vec::new(),
                p: Vec::new(),
            }
        });
        if l.episode != entry.p.len() {
            return Err(CompareError::EpisodeOrder {
                file: name,
                line: l.number,
                task: l.task.clone(),
                method: l.method.clone(),
                seed: l.seed,
                expected: entry.p.len(),
                found: l.episode,
            });
        }
        entry.env_seeds.push(l.env_seed);
        entry.p.push(l.p);
    }
    let mut tasks: Vec<&str> = Vec::new();
    for l in &parsed {
        if !tasks.contains(&l.task.as_str()) {
            tasks.push(&l.task);
        }
    }
    for task in tasks {
        let of_task: Vec<&Line> = parsed.iter().filter(|l| l.task == task).collect();
        let Some(r) = implied_references(&of_task) else {
            continue;
        };
        for l in &of_task {
            let expected = (l.ret - r.random) / (r.expert - r.random);
            if (expected - l.p).abs() > P_TOLERANCE {
                return Err(CompareError::PNotOfReturn {
                    file: name,
                    line: l.number,
                    task: task.to_string(),
                    ret: l.ret,
                    expected,
                    found: l.p,
                });
            }
        }
        out.references.insert(task.to_string(), r);
    }
    Ok(out)
}

/// What the sources hold: the rows, and each task's references (where the episodes tell them).
#[derive(Debug, Clone, PartialEq)]
pub struct Comparison {
    /// The rows: tasks in the order the sources first name them, then labels in the order
    /// given, then methods with CILO first.
    pub rows: Vec<Row>,
    /// Each task's references and the file they were read from.
    pub references: Vec<(String, References)>,
    /// The `--seed` items the rows were picked with, joined by commas; empty for every seed.
    pub seeds: String,
}

/// Whether two rows hold the same seeds with the same episodes: their start states and P.
fn same_scores(a: &Row, b: &Row) -> bool {
    a.seeds.len() == b.seeds.len()
        && a.seeds
            .iter()
            .zip(&b.seeds)
            .all(|(s, t)| (s.seed, &s.env_seeds, &s.p) == (t.seed, &t.env_seeds, &t.p))
}

/// Whether two references are the same up to the rounding of the files' digits.
fn same_references(a: References, b: References) -> bool {
    let scale = (a.expert - a.random).abs().max(1.0);
    (a.expert - b.expert).abs() <= 1e-6 * scale && (a.random - b.random).abs() <= 1e-6 * scale
}

/// Reads every source and groups its episodes into rows.
pub fn read(sources: &[Source]) -> Result<Comparison, CompareError> {
    read_seeds(sources, &SeedFilter::all())
}

/// Reads every source and groups the episodes of the seeds `seeds` picks into rows; an item of
/// `seeds` that picks no seed of any source is refused.
pub fn read_seeds(sources: &[Source], seeds: &SeedFilter) -> Result<Comparison, CompareError> {
    if sources.is_empty() {
        return Err(CompareError::NoSources);
    }
    let mut labels: Vec<&str> = Vec::new();
    let mut tasks: Vec<String> = Vec::new();
    let mut references: Vec<(String, References, String)> = Vec::new();
    // (label, task, method) -> seeds by seed
    let mut rows: BTreeMap<(String, String, String), BTreeMap<u64, SeedScores>> = BTreeMap::new();
    let mut method_order: Vec<String> = Vec::new();
    // the seeds each label's sources hold
    let mut of_label: BTreeMap<&str, BTreeSet<u64>> = BTreeMap::new();
    for src in sources {
        let file = src.file.display().to_string();
        let episodes = read_file(&src.file)?;
        if !labels.contains(&src.label.as_str()) {
            labels.push(&src.label);
        }
        for (task, r) in &episodes.references {
            match references.iter().find(|(t, _, _)| t == task) {
                Some((_, first, first_file)) if !same_references(*first, *r) => {
                    return Err(CompareError::References {
                        task: task.clone(),
                        first: first_file.clone(),
                        first_expert: first.expert,
                        first_random: first.random,
                        second: file,
                        second_expert: r.expert,
                        second_random: r.random,
                    });
                }
                Some(_) => {}
                None => references.push((task.clone(), *r, file.clone())),
            }
        }
        for key in &episodes.order {
            let (task, method, seed) = key;
            of_label.entry(&src.label).or_default().insert(*seed);
            if !seeds.contains(*seed) {
                continue;
            }
            if !tasks.contains(task) {
                tasks.push(task.clone());
            }
            if !method_order.contains(method) {
                method_order.push(method.clone());
            }
            let scores = episodes.seeds[key].clone();
            let row = rows
                .entry((src.label.clone(), task.clone(), method.clone()))
                .or_default();
            if let Some(first) = row.get(seed) {
                return Err(CompareError::SeedTwice {
                    row: format!("`{}` {task} {method}", src.label),
                    seed: *seed,
                    first: first.file.clone(),
                    second: file,
                });
            }
            row.insert(*seed, scores);
        }
    }
    seeds.check(&of_label.values().flatten().copied().collect())?;
    if let Some((label, held)) = of_label
        .iter()
        .find(|(_, held)| !held.iter().any(|s| seeds.contains(*s)))
    {
        return Err(CompareError::LabelWithoutSeeds {
            filter: seeds.describe(),
            label: label.to_string(),
            present: list(held),
        });
    }
    let method_rank = |m: &str| -> (usize, usize) {
        let group = match m {
            "cilo" => 0,
            AGENT_METHOD => 2,
            _ => 1,
        };
        (group, method_order.iter().position(|x| x == m).unwrap_or(0))
    };
    let mut out: Vec<Row> = rows
        .into_iter()
        .map(|((label, task, method), seeds)| Row {
            label,
            task,
            method,
            seeds: seeds.into_values().collect(),
        })
        .collect();
    out.sort_by_key(|r| {
        (
            tasks.iter().position(|t| *t == r.task).unwrap_or(0),
            method_rank(&r.method).0,
            labels.iter().position(|l| *l == r.label).unwrap_or(0),
            method_rank(&r.method).1,
        )
    });
    // The expert agent of one task on the same seeds' start states plays the same episodes in
    // every reproduction that played it: one row, under the first label, not one per label.
    let mut kept: Vec<Row> = Vec::with_capacity(out.len());
    for row in out {
        let repeated = row.method == AGENT_METHOD
            && kept
                .iter()
                .any(|k| k.method == AGENT_METHOD && k.task == row.task && same_scores(k, &row));
        if !repeated {
            kept.push(row);
        }
    }
    let out = kept;
    let references = tasks
        .iter()
        .filter_map(|t| {
            references
                .iter()
                .find(|(task, _, _)| task == t)
                .map(|(task, r, _)| (task.clone(), *r))
        })
        .collect();
    Ok(Comparison {
        rows: out,
        references,
        seeds: seeds.describe(),
    })
}

/// CILO's row against another row of its task.
#[derive(Debug, Clone, PartialEq)]
pub struct Difference {
    /// The index of the CILO row in [`Comparison::rows`].
    pub cilo: usize,
    /// The index of the other row.
    pub other: usize,
    /// CILO's mean P minus the other's.
    pub diff: f64,
    /// Its 95% interval (both rows resampled independently, as in `results.md`).
    pub interval: Interval,
    /// The 95% interval of the paired difference, episode by episode on the same start
    /// states: where both rows have the same seeds, each with the same start states and as many
    /// episodes.
    pub paired: Option<Interval>,
    /// Seeds the two rows share whose episodes start from the same states.
    pub same_starts: usize,
    /// Seeds the two rows share.
    pub shared_seeds: usize,
}

/// Every CILO row against every other row of its task: each other method's, and the CILO rows
/// of later labels.
pub fn differences(c: &Comparison) -> Vec<Difference> {
    let mut out = Vec::new();
    for (i, a) in c.rows.iter().enumerate() {
        if a.method != "cilo" {
            continue;
        }
        for (j, b) in c.rows.iter().enumerate() {
            if j == i || b.task != a.task || (b.method == "cilo" && j < i) {
                continue;
            }
            let Some(interval) = difference_interval(&a.episode_p(), &b.episode_p()) else {
                continue;
            };
            let shared: Vec<(&SeedScores, &SeedScores)> = a
                .seeds
                .iter()
                .filter_map(|s| b.seeds.iter().find(|t| t.seed == s.seed).map(|t| (s, t)))
                .collect();
            let same_starts = shared
                .iter()
                .filter(|(s, t)| {
                    let n = s.env_seeds.len().min(t.env_seeds.len());
                    n > 0 && s.env_seeds[..n] == t.env_seeds[..n]
                })
                .count();
            let all_paired = same_starts == a.seeds.len()
                && same_starts == b.seeds.len()
                && shared.iter().all(|(s, t)| s.p.len() == t.p.len());
            let pairs: Vec<(&[f64], &[f64])> =
                shared.iter().map(|(s, t)| (&s.p[..], &t.p[..])).collect();
            out.push(Difference {
                cilo: i,
                other: j,
                diff: a.p_mean_std().0 - b.p_mean_std().0,
                interval,
                paired: if all_paired {
                    intervals::paired_difference_interval(&pairs)
                } else {
                    None
                },
                same_starts,
                shared_seeds: shared.len(),
            });
        }
    }
    out
}

fn row_name(r: &Row) -> String {
    format!("`{}` {}", r.label, r.method)
}

/// The comparison as Markdown: one table of the rows, one of CILO against the others.
pub fn markdown(c: &Comparison) -> String {
    let mut md = format!(
        "# Rows compared from their episodes.csv\n\nEach row is one label's seeds of one task and method. P of a seed is the mean over its episodes; the row's P the mean +- std over its seeds. The 95% interval is the two-level bootstrap of `results.md` ({} draws, fixed seed): seeds with replacement, then each drawn seed's episodes.{}\n\n| task | label | method | seeds | P of each seed | P (mean +- std) | P, 95% interval | median episode P | episodes under P {} |\n|---|---|---|---|---|---|---|---|---|\n",
        intervals::RESAMPLES,
        if c.seeds.is_empty() {
            String::new()
        } else {
            format!(" Only the seeds `--seed {}` picks are compared.", c.seeds)
        },
        FAILED_BELOW
    );
    for r in &c.rows {
        let (m, s) = r.p_mean_std();
        let interval = intervals::interval(&r.episode_p())
            .map(|i| format!("[{:.3}, {:.3}]", i.lo, i.hi))
            .unwrap_or_else(|| "-".into());
        let seeds = r
            .seeds
            .iter()
            .map(|s| s.seed.to_string())
            .collect::<Vec<_>>()
            .join(", ");
        let per_seed = r
            .p_seeds()
            .iter()
            .map(|p| format!("{p:.3}"))
            .collect::<Vec<_>>()
            .join(", ");
        let spread = r.spread();
        md.push_str(&format!(
            "| {} | {} | {} | {seeds} | {per_seed} | {m:.3} +- {s:.3} | {interval} | {:.3} | {} of {} |\n",
            r.task, r.label, r.method, spread.p_median, spread.failed, spread.episodes
        ));
    }
    let diffs = differences(c);
    if !diffs.is_empty() {
        md.push_str("\n**CILO against the other rows of its task.** CILO's P minus the row's, the two rows resampled independently: ahead or behind where the 95% interval leaves out zero, not separated where it holds it. \"Same start states\" counts the seeds both rows have whose episodes start from the same states. Where every seed of both rows is one of those, the paired interval resamples episode indices, each drawn index taking both rows' episode from that start state, so that how hard a start state is cancels out (a tighter measure of the same difference). Rows from other machines also differ in rounding.\n\n| task | CILO row | against | CILO - row | 95% interval | CILO is | same start states | paired 95% interval | CILO is, paired |\n|---|---|---|---|---|---|---|---|---|\n");
        for d in &diffs {
            let (a, b) = (&c.rows[d.cilo], &c.rows[d.other]);
            let (paired, paired_word) = match d.paired {
                Some(p) => (
                    format!("[{:+.3}, {:+.3}]", p.lo, p.hi),
                    Verdict::of(p).word(),
                ),
                None => ("-".to_string(), "-"),
            };
            md.push_str(&format!(
                "| {} | {} | {} | {:+.3} | [{:+.3}, {:+.3}] | {} | {} of {} seeds | {paired} | {paired_word} |\n",
                a.task,
                row_name(a),
                row_name(b),
                d.diff,
                d.interval.lo,
                d.interval.hi,
                Verdict::of(d.interval).word(),
                d.same_starts,
                d.shared_seeds
            ));
        }
    }
    if !c.references.is_empty() {
        md.push_str(
            "\n**References** (as the episodes' returns and P imply them; every source agrees): ",
        );
        let parts: Vec<String> = c
            .references
            .iter()
            .map(|(t, r)| format!("{t} expert {:.1}, random {:.1}", r.expert, r.random))
            .collect();
        md.push_str(&parts.join("; "));
        md.push_str(".\n");
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, name: &str, body: &str) -> PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, format!("{HEADER}\n{body}")).unwrap();
        p
    }

    /// A file of CILO's seed 0 on task `T`, its episodes from env seed `first` on.
    fn cilo_seed0(dir: &Path, name: &str, first: u64, returns: &[f64]) -> PathBuf {
        write(dir, name, &seed_lines("T", "cilo", 0, first, returns))
    }

    /// Lines of one seed with P = (return - 0) / (100 - 0), starting from env seed `first`.
    fn seed_lines(task: &str, method: &str, seed: u64, first: u64, returns: &[f64]) -> String {
        returns
            .iter()
            .enumerate()
            .map(|(k, r)| {
                format!(
                    "{task},{method},{seed},{k},{},{r},{}\n",
                    first + k as u64,
                    r / 100.0
                )
            })
            .collect()
    }

    fn source(label: &str, file: &Path) -> Source {
        Source {
            label: label.into(),
            file: file.to_path_buf(),
        }
    }

    #[test]
    fn rows_from_two_files_are_pooled_by_label_and_compared_with_their_interval() {
        let dir = tempfile::tempdir().unwrap();
        let a = write(
            dir.path(),
            "a.csv",
            &(seed_lines("T", "cilo", 0, 10, &[99.0, 101.0, 100.0])
                + &seed_lines("T", "bc", 0, 10, &[80.0, 82.0, 81.0])),
        );
        let b = write(
            dir.path(),
            "b.csv",
            &(seed_lines("T", "cilo", 1, 11, &[98.0, 100.0, 99.0])
                + &seed_lines("T", "bco", 1, 11, &[99.0, 99.5, 98.5])),
        );
        let c = read(&[source("x", &a), source("x", &b)]).unwrap();
        let names: Vec<(&str, &str)> = c
            .rows
            .iter()
            .map(|r| (r.label.as_str(), r.method.as_str()))
            .collect();
        assert_eq!(names, [("x", "cilo"), ("x", "bc"), ("x", "bco")]);
        let p = c.rows[0].p_seeds();
        assert!(
            (p[0] - 1.0).abs() < 1e-12 && (p[1] - 0.99).abs() < 1e-12,
            "{p:?}"
        );
        let r = c.references[0].1;
        assert!((r.expert - 100.0).abs() < 1e-9 && r.random.abs() < 1e-9);
        let d = differences(&c);
        assert_eq!(d.len(), 2);
        assert!((d[0].diff - (0.995 - 0.81)).abs() < 1e-12);
        assert_eq!(Verdict::of(d[0].interval), Verdict::Ahead);
        assert_eq!((d[0].same_starts, d[0].shared_seeds), (1, 1));
        assert_eq!((d[1].same_starts, d[1].shared_seeds), (1, 1));
        // Against BC (seed 0 only) CILO's seed 1 has no partner: not paired, nor against BCO.
        assert_eq!((d[0].paired, d[1].paired), (None, None));
        let md = markdown(&c);
        assert!(md.contains("| T | `x` cilo | `x` bc | +0.185 |"), "{md}");
    }

    #[test]
    fn the_expert_agent_on_the_same_episodes_in_two_sources_is_one_row() {
        let dir = tempfile::tempdir().unwrap();
        let agent = seed_lines("T", AGENT_METHOD, 0, 10, &[97.0, 99.0]);
        let a = write(
            dir.path(),
            "a.csv",
            &(seed_lines("T", "cilo", 0, 10, &[90.0, 91.0]) + &agent),
        );
        let b = write(
            dir.path(),
            "b.csv",
            &(seed_lines("T", "cilo", 0, 10, &[95.0, 96.0]) + &agent),
        );
        let names = |c: &Comparison| -> Vec<(String, String)> {
            c.rows
                .iter()
                .map(|r| (r.label.clone(), r.method.clone()))
                .collect()
        };
        let c = read(&[source("one", &a), source("two", &b)]).unwrap();
        let row = |l: &str, m: &str| (l.to_string(), m.to_string());
        assert_eq!(
            names(&c),
            [
                row("one", "cilo"),
                row("two", "cilo"),
                row("one", AGENT_METHOD)
            ]
        );
        // Each CILO row against the other and the agent once: three differences, not five.
        assert_eq!(differences(&c).len(), 3);
        // On other episodes it is a row of its own: other returns, other start states, another
        // seed, a seed more, or the same lines under another task.
        for (what, other) in [
            (
                "returns",
                seed_lines("T", AGENT_METHOD, 0, 10, &[97.0, 98.0]),
            ),
            (
                "starts",
                seed_lines("T", AGENT_METHOD, 0, 20, &[97.0, 99.0]),
            ),
            ("seed", seed_lines("T", AGENT_METHOD, 1, 10, &[97.0, 99.0])),
            (
                "seeds",
                agent.clone() + &seed_lines("T", AGENT_METHOD, 1, 11, &[97.0, 99.0]),
            ),
        ] {
            let b = write(
                dir.path(),
                "b.csv",
                &(seed_lines("T", "cilo", 0, 10, &[95.0, 96.0]) + &other),
            );
            let c = read(&[source("one", &a), source("two", &b)]).unwrap();
            assert_eq!(names(&c).len(), 4, "other {what}");
        }
        let b = write(
            dir.path(),
            "b.csv",
            &(seed_lines("U", "cilo", 0, 10, &[95.0, 96.0])
                + &seed_lines("U", AGENT_METHOD, 0, 10, &[97.0, 99.0])),
        );
        let c = read(&[source("one", &a), source("two", &b)]).unwrap();
        assert_eq!(names(&c).len(), 4, "another task");
    }

    #[test]
    fn cilo_rows_of_two_labels_are_compared_once_and_start_states_are_told_apart() {
        let dir = tempfile::tempdir().unwrap();
        let a = cilo_seed0(dir.path(), "a.csv", 10, &[90.0, 91.0]);
        let b = cilo_seed0(dir.path(), "b.csv", 500, &[95.0, 96.0]);
        let c = read(&[source("one", &a), source("two", &b)]).unwrap();
        let d = differences(&c);
        assert_eq!(d.len(), 1);
        assert_eq!((d[0].cilo, d[0].other), (0, 1));
        assert!((d[0].diff + 0.05).abs() < 1e-12);
        assert_eq!((d[0].same_starts, d[0].shared_seeds), (0, 1));
        assert_eq!(d[0].paired, None, "other start states");
        // The same start states: paired, and the 0.05 gap on every episode is all it sees.
        let b = cilo_seed0(dir.path(), "b.csv", 10, &[95.0, 96.0]);
        let d = differences(&read(&[source("one", &a), source("two", &b)]).unwrap());
        let p = d[0].paired.expect("one seed, the same start states");
        assert!(
            (p.lo + 0.05).abs() < 1e-12 && (p.hi + 0.05).abs() < 1e-12,
            "{p:?}"
        );
    }

    #[test]
    fn each_bad_file_is_refused_with_its_file_line_and_field() {
        let dir = tempfile::tempdir().unwrap();
        let err = |body: &str| {
            let f = write(dir.path(), "bad.csv", body);
            read(&[source("x", &f)]).unwrap_err().to_string()
        };
        let e = err("T,cilo,0,0,10,abc,0.5\n");
        assert!(
            e.contains("bad.csv: line 2: field `return`: expected a finite number, found `abc`"),
            "{e}"
        );
        let e = err("T,cilo,0,0,10,50\n");
        assert!(
            e.contains("line 2: expected 7 comma-separated fields"),
            "{e}"
        );
        let e = err("T,cilo,0,1,10,50,0.5\n");
        assert!(
            e.contains("field `episode`: expected episode 0 of T cilo seed 0"),
            "{e}"
        );
        let e = err("T,cilo,-1,0,10,50,0.5\n");
        assert!(
            e.contains("field `seed`: expected a non-negative integer, found `-1`"),
            "{e}"
        );
        let e = err("T,cilo,0,0,10,50,NaN\n");
        assert!(e.contains("field `p`: expected a finite number"), "{e}");
        let e = err("");
        assert!(e.contains("no episodes after the header"), "{e}");
        // three lines, one of whose P is not its return under the others' map
        let e = err("T,cilo,0,0,10,0,0\nT,cilo,0,1,11,100,1\nT,cilo,0,2,12,50,0.6\n");
        assert!(e.contains("line 4: field `p`: expected 0.5"), "{e}");
        let f = dir.path().join("header.csv");
        std::fs::write(&f, "task,method\n").unwrap();
        let e = read(&[source("x", &f)]).unwrap_err().to_string();
        assert!(e.contains("header.csv: line 1: expected the header"), "{e}");
        let e = read(&[source("x", &dir.path().join("missing.csv"))])
            .unwrap_err()
            .to_string();
        assert!(e.contains("missing.csv: reading the file"), "{e}");
        assert!(matches!(read(&[]), Err(CompareError::NoSources)));
    }

    #[test]
    fn a_seed_filter_keeps_only_its_seeds_of_every_source_and_refuses_what_picks_none() {
        let dir = tempfile::tempdir().unwrap();
        let agent = |seed| seed_lines("T", AGENT_METHOD, seed, 10 + seed, &[100.0, 99.0]);
        // seed 1 before seed 0, and a task U that only seed 1 has
        let a = write(
            dir.path(),
            "a.csv",
            &(seed_lines("T", "cilo", 1, 11, &[97.0, 98.0])
                + &seed_lines("U", "cilo", 1, 11, &[50.0, 60.0])
                + &seed_lines("T", "cilo", 0, 10, &[95.0, 96.0])
                + &agent(0)
                + &agent(1)),
        );
        let b = write(
            dir.path(),
            "b.csv",
            &(seed_lines("T", "cilo", 0, 10, &[90.0, 91.0]) + &agent(0)),
        );
        let sources = [source("a", &a), source("b", &b)];
        let pick = |items: &[&str]| read_seeds(&sources, &SeedFilter::parse(items).unwrap());
        let rows = |c: &Comparison| -> Vec<(String, String, String, Vec<u64>)> {
            c.rows
                .iter()
                .map(|r| {
                    let seeds = r.seeds.iter().map(|s| s.seed).collect();
                    (r.task.clone(), r.label.clone(), r.method.clone(), seeds)
                })
                .collect()
        };
        let row = |t: &str, l: &str, m: &str, seeds: &[u64]| {
            (t.to_string(), l.to_string(), m.to_string(), seeds.to_vec())
        };
        // every seed: the agent's rows differ (seeds 0 and 1 against seed 0), so both stay
        let all = read(&sources).unwrap();
        assert_eq!(
            rows(&all),
            [
                row("T", "a", "cilo", &[0, 1]),
                row("T", "b", "cilo", &[0]),
                row("T", "a", AGENT_METHOD, &[0, 1]),
                row("T", "b", AGENT_METHOD, &[0]),
                row("U", "a", "cilo", &[1]),
            ]
        );
        assert!(all.seeds.is_empty() && !markdown(&all).contains("--seed"));
        // seed 0 alone: the agent plays the same episodes under both labels, so one row, and
        // U (only seed 1) is gone with its references
        let zero = pick(&["0"]).unwrap();
        assert_eq!(
            rows(&zero),
            [
                row("T", "a", "cilo", &[0]),
                row("T", "b", "cilo", &[0]),
                row("T", "a", AGENT_METHOD, &[0]),
            ]
        );
        let tasks: Vec<&str> = zero.references.iter().map(|(t, _)| t.as_str()).collect();
        assert_eq!(tasks, ["T"]);
        let d = differences(&zero);
        assert_eq!(d.len(), 3);
        assert!(d.iter().all(|d| d.paired.is_some()), "{d:?}");
        assert!(markdown(&zero).contains("Only the seeds `--seed 0` picks are compared."));
        // a range, a spaced item and a list in two arguments pick the same (of `a` alone:
        // `b` has no seed 1)
        let pick_a = |items: &[&str]| {
            read_seeds(&sources[..1], &SeedFilter::parse(items).unwrap())
                .unwrap()
                .rows
        };
        assert_eq!(pick_a(&["1..2"]), pick_a(&[" 1 "]));
        assert_eq!(pick_a(&["1"]).len(), 3);
        assert_eq!(pick_a(&["1"])[0].seeds[0].seed, 1);
        assert_eq!(
            pick(&["0,1"]).unwrap().rows,
            pick(&["0", "1"]).unwrap().rows
        );
        assert_eq!(pick(&["0, 1"]).unwrap().rows, all.rows);
        let filter = SeedFilter::parse(&["0", "2..4"]).unwrap();
        assert!((0..=5).all(|s| filter.contains(s) == matches!(s, 0 | 2 | 3)));
        assert_eq!(filter.describe(), "0,2..4");
        let top = SeedFilter::parse(&[u64::MAX.to_string()]).unwrap();
        assert!(top.contains(u64::MAX) && !top.contains(0) && !top.describe().is_empty());
        // items that are not seeds or ranges, named with the argument they came in
        for (arg, item) in [
            ("x", "x"),
            ("-1", "-1"),
            ("2..2", "2..2"),
            ("3..1", "3..1"),
            ("1..", "1.."),
            ("..2", "..2"),
            ("", ""),
            ("0,", ""),
            ("0,x", "x"),
        ] {
            let e = SeedFilter::parse(&[arg]).unwrap_err().to_string();
            let want = format!("`--seed {arg}`: item `{item}`: expected a seed");
            assert!(e.starts_with(&want), "{e}");
        }
        // items that pick no seed of any source
        for (item, what) in [("5", "seed 5"), ("2..4", "a seed from 2 to 3")] {
            let e = pick(&["0", item]).unwrap_err().to_string();
            assert_eq!(
                e,
                format!("`--seed {item}`: no source holds {what}; the sources hold seeds 0, 1")
            );
        }
        // a label none of whose seeds is picked would vanish: refused
        let c = cilo_seed0(dir.path(), "c.csv", 10, &[90.0]);
        let e = read_seeds(
            &[source("a", &a), source("c", &c)],
            &SeedFilter::parse(&["1"]).unwrap(),
        )
        .unwrap_err()
        .to_string();
        assert_eq!(e, "`--seed 1` picks none of label `c`'s seeds (0)");
    }

    #[test]
    fn sources_that_disagree_on_references_or_give_a_seed_twice_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let a = cilo_seed0(dir.path(), "a.csv", 10, &[90.0, 91.0]);
        // the same returns scored against an expert return of 200
        let b = write(
            dir.path(),
            "b.csv",
            "T,bc,0,0,10,90,0.45\nT,bc,0,1,11,92,0.46\n",
        );
        let e = read(&[source("x", &a), source("y", &b)])
            .unwrap_err()
            .to_string();
        assert!(e.contains("different references"), "{e}");
        assert!(e.contains("a.csv") && e.contains("b.csv"), "{e}");
        let e = read(&[source("x", &a), source("x", &a)])
            .unwrap_err()
            .to_string();
        assert!(e.contains("row `x` T cilo: seed 0 comes from both"), "{e}");
        // under two labels the same file is two rows
        assert_eq!(
            read(&[source("x", &a), source("y", &a)])
                .unwrap()
                .rows
                .len(),
            2
        );
    }

    #[test]
    fn a_source_is_a_directory_or_a_file_with_or_without_a_label() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path().display().to_string();
        let s = Source::parse(&format!("{d}/")).unwrap();
        assert_eq!(s.file, dir.path().join(FILE));
        assert_eq!(s.label, d);
        let s = Source::parse(&format!("two nets={d}/x.csv")).unwrap();
        assert_eq!(
            (s.label.as_str(), s.file.clone()),
            ("two nets", dir.path().join("x.csv"))
        );
        assert!(Source::parse("=x").is_err() && Source::parse("x=").is_err());
        let odd = dir.path().join("a=b");
        std::fs::create_dir(&odd).unwrap();
        let s = Source::parse(odd.to_str().unwrap()).unwrap();
        assert_eq!(s.file, odd.join(FILE));
    }
}
