//! Which subjects a recordings path holds, for every real dataset the readers know: one subject
//! per file (Kaya `.mat`, BCI IV 2a `.gdf` of one session) or per folder (an EEGMMIDB subject's
//! EDF runs), sorted by name. `copilot calibrate` and the study both find their subjects here.

use super::bci2a::Session;
use super::eegmmidb;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use thiserror::Error;

/// A real motor-imagery dataset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Dataset {
    /// Kaya et al. 2018 HaLT `.mat` files.
    Kaya,
    /// BCI Competition IV 2a `.gdf` files (`A0nT.gdf`, `A0nE.gdf`).
    Bci2a,
    /// PhysioNet EEGMMIDB EDF+ runs, one folder per subject (`S001/S001R04.edf`, ...).
    Eegmmidb,
}

impl Dataset {
    pub const ALL: [Dataset; 3] = [Dataset::Kaya, Dataset::Bci2a, Dataset::Eegmmidb];

    /// The dataset's name in file names, tables and command lines.
    pub fn name(self) -> &'static str {
        match self {
            Dataset::Kaya => "kaya",
            Dataset::Bci2a => "bci2a",
            Dataset::Eegmmidb => "eegmmidb",
        }
    }
}

/// One subject's recordings: a file, or an EEGMMIDB subject folder.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SubjectRecording {
    /// 1-based: the number in the name (`S003`, `A03T.gdf`) for BCI IV 2a and EEGMMIDB, the
    /// position by name for Kaya (whose names hold dates, not subject numbers).
    pub subject: u32,
    pub path: PathBuf,
}

/// Why no subjects were found.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum DiscoverError {
    #[error("{path}: no such file or folder")]
    Missing { path: String },
    #[error("cannot list {path}: {detail}")]
    List { path: String, detail: String },
    #[error("{path}: {what}")]
    Empty { path: String, what: String },
}

/// The subjects under `path`: a file is one subject; a folder holds one subject per matching
/// file (or, for EEGMMIDB, is one subject folder or holds one per subfolder). For BCI IV 2a
/// only files of `session` count (`T`: training, `E`: evaluation).
pub fn subjects(
    dataset: Dataset,
    path: &Path,
    session: Session,
) -> Result<Vec<SubjectRecording>, DiscoverError> {
    let shown = || path.display().to_string();
    if !path.exists() {
        return Err(DiscoverError::Missing { path: shown() });
    }
    let found: Vec<PathBuf> = match dataset {
        Dataset::Eegmmidb => {
            if path.is_file() || eegmmidb::run_file(path, 4).is_ok() {
                vec![path.to_path_buf()]
            } else {
                sorted_entries(path, |d| d.is_dir() && eegmmidb::run_file(d, 4).is_ok())?
            }
        }
        _ if path.is_file() => vec![path.to_path_buf()],
        Dataset::Kaya => sorted_entries(path, |f| has_ext(f, "mat"))?,
        Dataset::Bci2a => {
            let letter = match session {
                Session::Training => "T",
                Session::Evaluation => "E",
            };
            sorted_entries(path, |f| {
                has_ext(f, "gdf")
                    && f.file_stem()
                        .and_then(|s| s.to_str())
                        .is_some_and(|s| s.ends_with(letter))
            })?
        }
    };
    if found.is_empty() {
        let what = match (dataset, session) {
            (Dataset::Kaya, _) => "no .mat files".to_string(),
            (Dataset::Bci2a, Session::Training) => "no A0nT.gdf files".to_string(),
            (Dataset::Bci2a, Session::Evaluation) => "no A0nE.gdf files".to_string(),
            (Dataset::Eegmmidb, _) => "no EEGMMIDB subject here: give a subject folder with its SxxxR04.edf .. R14.edf runs (e.g. tests/data/eegmmidb/S001) or a folder of such subject folders".to_string(),
        };
        return Err(DiscoverError::Empty {
            path: shown(),
            what,
        });
    }
    Ok(found
        .into_iter()
        .enumerate()
        .map(|(i, p)| {
            let position = u32::try_from(i + 1).unwrap_or(u32::MAX);
            let subject = match dataset {
                Dataset::Kaya => position,
                _ => number_in(&p).filter(|&n| n > 0).unwrap_or(position),
            };
            SubjectRecording { subject, path: p }
        })
        .collect())
}

fn sorted_entries(dir: &Path, keep: impl Fn(&Path) -> bool) -> Result<Vec<PathBuf>, DiscoverError> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| DiscoverError::List {
            path: dir.display().to_string(),
            detail: e.to_string(),
        })?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| keep(p))
        .collect();
    v.sort();
    Ok(v)
}

fn has_ext(p: &Path, ext: &str) -> bool {
    p.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case(ext))
}

/// The first run of digits in a name like `S001` or `A03T.gdf`.
fn number_in(p: &Path) -> Option<u32> {
    let name = p.file_stem()?.to_str()?;
    let digits: String = name
        .chars()
        .skip_while(|c| !c.is_ascii_digit())
        .take_while(|c| c.is_ascii_digit())
        .collect();
    digits.parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn touch(p: &Path) {
        std::fs::write(p, b"x").unwrap();
    }

    #[test]
    fn subjects_are_numbered_by_name_or_position() {
        assert_eq!(number_in(Path::new("/d/A03T.gdf")), Some(3));
        assert_eq!(number_in(Path::new("/d/S001")), Some(1));
        assert_eq!(number_in(Path::new("/d/none.gdf")), None);
        let d = tempfile::tempdir().unwrap();
        for f in [
            "A03T.gdf",
            "A01T.gdf",
            "A01E.gdf",
            "notes.txt",
            "B.mat",
            "A.mat",
        ] {
            touch(&d.path().join(f));
        }
        let t = subjects(Dataset::Bci2a, d.path(), Session::Training).unwrap();
        assert_eq!(t.iter().map(|s| s.subject).collect::<Vec<_>>(), [1, 3]);
        let e = subjects(Dataset::Bci2a, d.path(), Session::Evaluation).unwrap();
        assert_eq!(e.len(), 1);
        assert!(e[0].path.ends_with("A01E.gdf"));
        let k = subjects(Dataset::Kaya, d.path(), Session::Training).unwrap();
        assert_eq!(k.iter().map(|s| s.subject).collect::<Vec<_>>(), [1, 2]);
        assert!(k[0].path.ends_with("A.mat"));
        // One file is one subject.
        let one = subjects(
            Dataset::Bci2a,
            &d.path().join("A03T.gdf"),
            Session::Training,
        );
        assert_eq!(one.unwrap()[0].subject, 3);
    }

    #[test]
    fn nothing_found_says_what_was_looked_for() {
        let d = tempfile::tempdir().unwrap();
        let e = subjects(Dataset::Eegmmidb, d.path(), Session::Training).unwrap_err();
        assert!(e.to_string().contains("SxxxR04.edf"), "{e}");
        let e = subjects(Dataset::Bci2a, d.path(), Session::Evaluation).unwrap_err();
        assert!(e.to_string().contains("A0nE.gdf"), "{e}");
        let gone = d.path().join("gone");
        assert_eq!(
            subjects(Dataset::Kaya, &gone, Session::Training),
            Err(DiscoverError::Missing {
                path: gone.display().to_string()
            })
        );
    }

    #[test]
    fn the_eegmmidb_subject_in_the_tree_is_subject_one() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../tests/data/eegmmidb");
        let s = subjects(Dataset::Eegmmidb, &root, Session::Training).unwrap();
        assert_eq!(s.len(), 1);
        assert_eq!(s[0].subject, 1);
        let s = subjects(Dataset::Eegmmidb, &root.join("S001"), Session::Training).unwrap();
        assert_eq!(s[0].subject, 1);
    }
}
