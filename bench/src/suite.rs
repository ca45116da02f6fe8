//! Suite files: a list of named cells, each a scene (with values deep-merged over its own
//! table), camera counts, frame rates, trackers and seeds, run as one sweep. The format:
//!
//! ```toml
//! seeds = "1..3"            # or [1, 2, 3]; a cell may override it
//! duration = 4.0            # s, optional: overrides each scene's (a cell's `set` wins)
//! trackers = ["mht", "sht"] # default for the cells (and the default when absent)
//!
//! [[cell]]
//! name = "pair-varied"                 # unique: letters, digits, - _ . + @
//! scene = "../studio-realistic.toml"   # relative to the suite file
//! cameras = [2]                        # optional: camera counts; default: the scene's
//! fps = [25.0]                         # optional; default: the scene's
//! trackers = ["mht"]                   # optional override
//! seeds = "1..8"                       # optional override
//! [cell.set]                           # optional: merged over the scene's table
//! rig = { kind = "pair", radius = 4.5, height = 2.0 }
//! ```
//!
//! Deep-merge ([`deep_merge`]): tables merge key by key and any other value replaces, except
//! that a table whose `kind` differs from the one it lands on replaces it whole (a pair rig
//! shares no keys with a random one). Paths inside `set` are relative to the scene, as the
//! scene's own are. Every cell's merged scene is parsed and checked with every camera count
//! and frame rate before anything runs; an error names the suite file, the line and the
//! field (`suite.toml:12: cell "pair-varied": set.subject.scale: must be between 0.5 and 2`).
use crate::sweep::{Job, TrackerKind};
use serde::de::{self, MapAccess, SeqAccess, Visitor};
use serde::{Deserialize, Deserializer};
use std::fmt::Write as _;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use toml::{Spanned, Table, Value};
use trellis_model::error::{parse_toml, read_to_string, Error, Result};
use trellis_sim::{Overrides, Scene};

/// A parsed, checked suite.
#[derive(Clone, Debug)]
pub struct Suite {
    pub path: PathBuf,
    pub cells: Vec<SuiteCell>,
}

/// One cell: the merged scene and what to sweep over it.
#[derive(Clone, Debug)]
pub struct SuiteCell {
    pub name: String,
    /// The scene file, for reference (the merged scene is `scene`).
    pub scene_path: PathBuf,
    pub scene: Arc<Scene>,
    /// Camera counts; `None` keeps the scene's.
    pub cameras: Vec<Option<usize>>,
    /// Frame rates; `None` keeps the scene's.
    pub fps: Vec<Option<f64>>,
    pub trackers: Vec<TrackerKind>,
    pub seeds: Vec<u64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSuite {
    seeds: Option<Spanned<Seeds>>,
    duration: Option<Spanned<f64>>,
    trackers: Option<Spanned<Vec<Spanned<String>>>>,
    #[serde(default)]
    cell: Vec<Spanned<RawCell>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCell {
    name: Spanned<String>,
    scene: Spanned<String>,
    cameras: Option<Spanned<Vec<Spanned<i64>>>>,
    fps: Option<Spanned<Vec<Spanned<f64>>>>,
    trackers: Option<Spanned<Vec<Spanned<String>>>>,
    seeds: Option<Spanned<Seeds>>,
    set: Option<SpanTable>,
}

/// `seeds`: a range string or a list.
enum Seeds {
    Text(String),
    List(Vec<i64>),
}

impl<'de> Deserialize<'de> for Seeds {
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Seeds;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a range \"a..b\" or a list of seeds [1, 2, 3]")
            }
            fn visit_str<E: de::Error>(self, v: &str) -> std::result::Result<Seeds, E> {
                Ok(Seeds::Text(v.to_string()))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut s: A) -> std::result::Result<Seeds, A::Error> {
                let mut v = Vec::new();
                while let Some(x) = s.next_element::<i64>()? {
                    v.push(x);
                }
                Ok(Seeds::List(v))
            }
        }
        d.deserialize_any(V)
    }
}

/// A TOML table that remembers where each key's value is, so that errors about `[cell.set]`
/// can name its line.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SpanTable(pub Vec<(String, Option<Range<usize>>, SpanValue)>);

#[derive(Clone, Debug, PartialEq)]
pub enum SpanValue {
    Table(SpanTable),
    Value(Value),
}

/// The key toml's deserializer uses to hand over a date-time as a map.
const DATETIME_KEY: &str = "$__toml_private_datetime";
/// toml's span protocol (that of `toml::Spanned`): a struct of this name with these fields
/// is given the value's span, when the value has one. Tables made implicitly by a deeper
/// header (`[cell.set.sensor]` without `[cell.set]`) have none, which `toml::Spanned`
/// cannot take; [`Located`] can.
const SPANNED: &str = "$__serde_spanned_private_Spanned";
const SPAN_FIELDS: [&str; 3] = [
    "$__serde_spanned_private_start",
    "$__serde_spanned_private_end",
    "$__serde_spanned_private_value",
];

/// A value with its span if it has one.
struct Located(Option<Range<usize>>, SpanValue);

impl<'de> Deserialize<'de> for Located {
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Located;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a TOML value")
            }
            fn visit_map<A: MapAccess<'de>>(self, mut m: A) -> std::result::Result<Located, A::Error> {
                let first = m.next_key::<String>()?;
                if first.as_deref() != Some(SPAN_FIELDS[0]) {
                    // No span: the table itself.
                    return table_or_datetime(m, first).map(|v| Located(None, v));
                }
                let start: usize = m.next_value()?;
                let _ = m.next_key::<String>()?;
                let end: usize = m.next_value()?;
                let _ = m.next_key::<String>()?;
                let v: SpanValue = m.next_value()?;
                Ok(Located(Some(start..end), v))
            }
        }
        d.deserialize_struct(SPANNED, &SPAN_FIELDS, V)
    }
}

fn table_or_datetime<'de, A: MapAccess<'de>>(
    mut m: A,
    first: Option<String>,
) -> std::result::Result<SpanValue, A::Error> {
    if first.as_deref() == Some(DATETIME_KEY) {
        let text: String = m.next_value()?;
        let dt = text.parse().map_err(de::Error::custom)?;
        return Ok(SpanValue::Value(Value::Datetime(dt)));
    }
    let mut out = Vec::new();
    let mut key = first;
    loop {
        let k = match key.take() {
            Some(k) => k,
            None => match m.next_key::<String>()? {
                Some(k) => k,
                None => break,
            },
        };
        let Located(span, v) = m.next_value()?;
        out.push((k, span, v));
    }
    Ok(SpanValue::Table(SpanTable(out)))
}

impl<'de> Deserialize<'de> for SpanTable {
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        match SpanValue::deserialize(d)? {
            SpanValue::Table(t) => Ok(t),
            SpanValue::Value(v) => Err(de::Error::custom(format!("expected a table, found {}", v.type_str()))),
        }
    }
}

impl<'de> Deserialize<'de> for SpanValue {
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = SpanValue;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a TOML value")
            }
            fn visit_bool<E>(self, v: bool) -> std::result::Result<SpanValue, E> {
                Ok(SpanValue::Value(Value::Boolean(v)))
            }
            fn visit_i64<E>(self, v: i64) -> std::result::Result<SpanValue, E> {
                Ok(SpanValue::Value(Value::Integer(v)))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> std::result::Result<SpanValue, E> {
                i64::try_from(v)
                    .map(|v| SpanValue::Value(Value::Integer(v)))
                    .map_err(|_| E::custom("integer out of range"))
            }
            fn visit_f64<E>(self, v: f64) -> std::result::Result<SpanValue, E> {
                Ok(SpanValue::Value(Value::Float(v)))
            }
            fn visit_str<E>(self, v: &str) -> std::result::Result<SpanValue, E> {
                Ok(SpanValue::Value(Value::String(v.to_string())))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut s: A) -> std::result::Result<SpanValue, A::Error> {
                let mut v = Vec::new();
                while let Some(x) = s.next_element::<Value>()? {
                    v.push(x);
                }
                Ok(SpanValue::Value(Value::Array(v)))
            }
            fn visit_map<A: MapAccess<'de>>(self, mut m: A) -> std::result::Result<SpanValue, A::Error> {
                let first = m.next_key::<String>()?;
                table_or_datetime(m, first)
            }
        }
        d.deserialize_any(V)
    }
}

impl SpanTable {
    /// The plain table.
    pub fn to_table(&self) -> Table {
        self.0
            .iter()
            .map(|(k, _, v)| {
                let v = match v {
                    SpanValue::Table(t) => Value::Table(t.to_table()),
                    SpanValue::Value(v) => v.clone(),
                };
                (k.clone(), v)
            })
            .collect()
    }

    /// Every key path (`subject.stature_m`) with the byte offset of its value, tables first;
    /// an implicit table takes the offset of its first entry.
    fn paths(&self, prefix: &str, out: &mut Vec<(String, usize)>) {
        for (k, span, v) in &self.0 {
            let p = if prefix.is_empty() {
                k.clone()
            } else {
                format!("{prefix}.{k}")
            };
            let at = out.len();
            if let SpanValue::Table(t) = v {
                t.paths(&p, out);
            }
            let start = span.as_ref().map(|s| s.start).or_else(|| out.get(at).map(|x| x.1));
            if let Some(start) = start {
                out.insert(at, (p, start));
            }
        }
    }
}

/// Deep-merges `over` into `base`: tables merge key by key, any other value replaces, and a
/// table whose `kind` differs from the base table's replaces it whole.
pub fn deep_merge(base: &mut Table, over: &Table) {
    for (k, v) in over {
        match (base.get_mut(k), v) {
            (Some(Value::Table(b)), Value::Table(o)) if !kind_differs(b, o) => deep_merge(b, o),
            _ => {
                base.insert(k.clone(), v.clone());
            }
        }
    }
}

fn kind_differs(base: &Table, over: &Table) -> bool {
    matches!((base.get("kind"), over.get("kind")), (Some(a), Some(b)) if a != b)
}

/// A table as TOML text with one key path per line — `key = value` lines, then `[a.b]`
/// headers — and each line's path (the table's for a header), so that a parse error's line
/// names the field.
pub fn render(table: &Table) -> (String, Vec<String>) {
    fn key(k: &str) -> String {
        if !k.is_empty() && k.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-') {
            k.to_string()
        } else {
            Value::String(k.to_string()).to_string()
        }
    }
    fn go(t: &Table, prefix: &[&str], text: &mut String, paths: &mut Vec<String>) {
        let join = |k: &str| prefix.iter().copied().chain([k]).collect::<Vec<_>>().join(".");
        for (k, v) in t.iter().filter(|(_, v)| !v.is_table()) {
            let _ = writeln!(text, "{} = {v}", key(k));
            paths.push(join(k));
        }
        for (k, v) in t {
            if let Value::Table(sub) = v {
                let path: Vec<&str> = prefix.iter().copied().chain([k.as_str()]).collect();
                let _ = writeln!(text, "[{}]", path.iter().map(|p| key(p)).collect::<Vec<_>>().join("."));
                paths.push(join(k));
                go(sub, &path, text, paths);
            }
        }
    }
    let (mut text, mut paths) = (String::new(), Vec::new());
    go(table, &[], &mut text, &mut paths);
    (text, paths)
}

/// 1-based line of byte `offset` in `text`.
fn line_of(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())].matches('\n').count() + 1
}

/// The field a scene error is about, from the rendered text's line paths: the line's path, or
/// for "unknown/missing field `x`" the path of `x` in the table the line is in.
fn field_of_parse_error(paths: &[String], tables: &[bool], line: usize, msg: &str) -> String {
    let Some(i) = line.checked_sub(1).filter(|&i| i < paths.len()) else {
        return String::new();
    };
    let path = &paths[i];
    let named = ["unknown field `", "missing field `"]
        .iter()
        .find_map(|p| msg.strip_prefix(p))
        .and_then(|rest| rest.split('`').next());
    match named {
        Some(x) if path.rsplit('.').next() == Some(x) => path.clone(),
        Some(x) if tables[i] => format!("{path}.{x}"),
        Some(x) => match path.rsplit_once('.') {
            Some((parent, _)) => format!("{parent}.{x}"),
            None => x.to_string(),
        },
        None => path.clone(),
    }
}

/// Context for one cell's errors.
struct CellCtx<'a> {
    suite: &'a Path,
    name: &'a str,
    /// Line of the cell's `scene` key.
    scene_line: usize,
    scene_path: &'a Path,
    /// Key paths of `[cell.set]` with their lines.
    set: Vec<(String, usize)>,
    /// Line of the suite's `duration`, when given.
    duration_line: Option<usize>,
}

impl CellCtx<'_> {
    fn err(&self, line: usize, msg: impl std::fmt::Display) -> Error {
        Error::parse(self.suite, line, format!("cell \"{}\": {msg}", self.name))
    }

    /// An error about `field` of the merged scene, at the `set` entry that gave it if any, the
    /// suite's `duration`, or else the cell's `scene` line naming the scene file.
    fn scene_error(&self, field: &str, msg: &str) -> Error {
        let segs = |p: &str| p.split('.').map(str::to_string).collect::<Vec<_>>();
        let f = segs(field);
        // The deepest `set` path that is the field or holds it, else one the field holds.
        let holding = self
            .set
            .iter()
            .filter(|(p, _)| f.starts_with(&segs(p)))
            .max_by_key(|(p, _)| segs(p).len());
        let held = self
            .set
            .iter()
            .find(|(p, _)| segs(p).starts_with(&f) && !field.is_empty());
        if let Some((_, line)) = holding.or(held) {
            return self.err(*line, format!("set.{field}: {msg}"));
        }
        if field == "duration" {
            if let Some(line) = self.duration_line {
                return Error::parse(self.suite, line, format!("duration: {msg} (cell \"{}\")", self.name));
            }
        }
        let field = if field.is_empty() {
            String::new()
        } else {
            format!("{field}: ")
        };
        self.err(
            self.scene_line,
            format!("scene {}: {field}{msg}", self.scene_path.display()),
        )
    }

    /// Maps an error from parsing the rendered merged scene.
    fn map_scene_error(&self, e: Error, paths: &[String], tables: &[bool]) -> Error {
        match e {
            Error::Parse { line, msg, .. } => {
                let field = field_of_parse_error(paths, tables, line, &msg);
                // The scene names a field it was given in its own message (`field: msg`).
                let msg = msg.strip_prefix(&format!("{field}: ")).unwrap_or(&msg);
                self.scene_error(&field, msg)
            }
            Error::Invalid { field, msg, .. } => self.scene_error(&field, &msg),
            other => self.err(self.scene_line, other),
        }
    }
}

impl Suite {
    /// Reads and checks a suite file.
    pub fn load(path: &Path) -> Result<Suite> {
        let text = read_to_string(path)?;
        Suite::parse(path, &text)
    }

    /// Parses and checks a suite; `path` names it in errors and anchors its scene paths.
    pub fn parse(path: &Path, text: &str) -> Result<Suite> {
        let raw: RawSuite = parse_toml(path, text).map_err(|e| name_the_key(e, text))?;
        let at = |span: Range<usize>| line_of(text, span.start);
        let err = |span: Range<usize>, msg: String| Error::parse(path, at(span), msg);
        if raw.cell.is_empty() {
            return Err(Error::parse(
                path,
                1,
                "cell: the suite has no [[cell]] tables; it needs at least one",
            ));
        }
        let seeds = raw.seeds.as_ref().map(|s| parse_seeds(s, &err)).transpose()?;
        let duration = raw.duration.as_ref().map(|d| (*d.get_ref(), at(d.span())));
        if let Some(d) = &raw.duration {
            if !(d.get_ref().is_finite() && *d.get_ref() > 0.0) {
                return Err(err(d.span(), "duration: must be a positive number of seconds".into()));
            }
        }
        let trackers = raw.trackers.as_ref().map(|t| parse_trackers(t, &err)).transpose()?;
        let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        let mut cells: Vec<SuiteCell> = Vec::new();
        for c in &raw.cell {
            let cell_line = at(c.span());
            let c = c.get_ref();
            let name = c.name.get_ref().trim().to_string();
            let ok_char = |ch: char| ch.is_alphanumeric() || "-_.+@".contains(ch);
            if name.is_empty() || !name.chars().all(ok_char) {
                return Err(err(
                    c.name.span(),
                    format!(
                        "cell.name: `{name}`: a cell name is letters, digits and - _ . + @ (it goes into runs.csv)"
                    ),
                ));
            }
            if cells.iter().any(|x| x.name == name) {
                return Err(err(c.name.span(), format!("cell.name: `{name}` names two cells")));
            }
            let cerr = |span: Range<usize>, msg: String| err(span, format!("cell \"{name}\": {msg}"));
            let seeds = match (&c.seeds, &seeds) {
                (Some(s), _) => parse_seeds(s, &cerr)?,
                (None, Some(s)) => s.clone(),
                (None, None) => {
                    return Err(Error::parse(
                        path,
                        cell_line,
                        format!("cell \"{name}\": seeds: none given (set `seeds` at the top or in the cell)"),
                    ))
                }
            };
            let trackers = match (&c.trackers, &trackers) {
                (Some(t), _) => parse_trackers(t, &cerr)?,
                (None, Some(t)) => t.clone(),
                (None, None) => TrackerKind::DEFAULT.to_vec(),
            };
            let cameras = match &c.cameras {
                None => vec![None],
                Some(v) => {
                    if v.get_ref().is_empty() {
                        return Err(cerr(v.span(), "cameras: the list is empty".into()));
                    }
                    let mut out = Vec::new();
                    for n in v.get_ref() {
                        let k = *n.get_ref();
                        if k < 1 {
                            return Err(cerr(n.span(), format!("cameras: {k}: a camera count is at least 1")));
                        }
                        if out.contains(&Some(k as usize)) {
                            return Err(cerr(n.span(), format!("cameras: {k} is listed twice")));
                        }
                        out.push(Some(k as usize));
                    }
                    out
                }
            };
            let fps = match &c.fps {
                None => vec![None],
                Some(v) => {
                    if v.get_ref().is_empty() {
                        return Err(cerr(v.span(), "fps: the list is empty".into()));
                    }
                    let mut out = Vec::new();
                    for f in v.get_ref() {
                        let x = *f.get_ref();
                        if !(x.is_finite() && x > 0.0) {
                            return Err(cerr(f.span(), format!("fps: {x}: must be a positive frame rate")));
                        }
                        if out.contains(&Some(x)) {
                            return Err(cerr(f.span(), format!("fps: {x} is listed twice")));
                        }
                        out.push(Some(x));
                    }
                    out
                }
            };
            let scene_path = dir.join(c.scene.get_ref());
            let scene_line = at(c.scene.span());
            let mut set_paths = Vec::new();
            if let Some(s) = &c.set {
                s.paths("", &mut set_paths);
            }
            let ctx = CellCtx {
                suite: path,
                name: &name,
                scene_line,
                scene_path: &scene_path,
                set: set_paths.into_iter().map(|(p, o)| (p, line_of(text, o))).collect(),
                duration_line: duration.map(|d| d.1),
            };
            let scene_text = read_to_string(&scene_path).map_err(|e| ctx.err(scene_line, format!("scene: {e}")))?;
            let mut table: Table =
                parse_toml(&scene_path, &scene_text).map_err(|e| ctx.err(scene_line, format!("scene: {e}")))?;
            if let Some((d, _)) = duration {
                table.insert("duration".into(), Value::Float(d));
            }
            if let Some(s) = &c.set {
                deep_merge(&mut table, &s.to_table());
            }
            let (rendered, paths) = render(&table);
            let tables: Vec<bool> = rendered.lines().map(|l| l.starts_with('[')).collect();
            let scene =
                Scene::from_toml(&scene_path, &rendered).map_err(|e| ctx.map_scene_error(e, &paths, &tables))?;
            // Every camera count and frame rate must make a valid scene too.
            for &n in &cameras {
                for &f in &fps {
                    let o = Overrides {
                        seed: Some(seeds[0]),
                        cameras: n,
                        fps: f,
                        ..Overrides::default()
                    };
                    if let Err(e) = scene.clone().apply(&o) {
                        let (what, span) = match (&e, &c.cameras, &c.fps) {
                            (Error::Invalid { field, .. }, Some(cs), _) if field.starts_with("rig") => {
                                (format!("cameras = {}: ", n.unwrap_or(0)), cs.span())
                            }
                            (_, _, Some(fs)) => (format!("fps = {}: ", f.unwrap_or(0.0)), fs.span()),
                            _ => (String::new(), c.scene.span()),
                        };
                        let msg = match e {
                            Error::Invalid { field, msg, .. } => format!("{field}: {msg}"),
                            other => other.to_string(),
                        };
                        return Err(cerr(span, format!("{what}{msg}")));
                    }
                }
            }
            cells.push(SuiteCell {
                name,
                scene_path,
                scene: Arc::new(scene),
                cameras,
                fps,
                trackers,
                seeds,
            });
        }
        Ok(Suite {
            path: path.to_path_buf(),
            cells,
        })
    }

    /// Every run of the suite in a fixed order: cells in file order, then cameras, frame
    /// rates, seeds and trackers as listed.
    pub fn jobs(&self) -> Vec<Job> {
        let mut out = Vec::new();
        for c in &self.cells {
            for &cameras in &c.cameras {
                for &fps in &c.fps {
                    for &seed in &c.seeds {
                        for &tracker in &c.trackers {
                            out.push(Job {
                                index: out.len(),
                                cell: c.name.clone(),
                                scene: Arc::clone(&c.scene),
                                overrides: Overrides {
                                    seed: Some(seed),
                                    cameras,
                                    fps,
                                    ..Overrides::default()
                                },
                                tracker,
                            });
                        }
                    }
                }
            }
        }
        out
    }
}

/// Prefixes a suite parse error with the key on its line when the message does not name it
/// (serde's "invalid type: integer `2`, expected a sequence" says what, not where).
fn name_the_key(e: Error, text: &str) -> Error {
    match e {
        Error::Parse { path, line, msg } => {
            let key = text
                .lines()
                .nth(line.wrapping_sub(1))
                .and_then(|l| l.split_once('='))
                .map(|(k, _)| k.trim().trim_matches('"').to_string())
                .filter(|k| !k.is_empty() && !k.starts_with('[') && !msg.contains(&format!("`{k}`")));
            let msg = match key {
                Some(k) => format!("{k}: {msg}"),
                None => msg,
            };
            Error::Parse { path, line, msg }
        }
        other => other,
    }
}

/// Checks a `seeds` value: a non-empty range `a..b` (inclusive) or list of distinct seeds ≥ 0.
fn parse_seeds(s: &Spanned<Seeds>, err: &dyn Fn(Range<usize>, String) -> Error) -> Result<Vec<u64>> {
    let bad = |m: String| err(s.span(), format!("seeds: {m}"));
    let v: Vec<i64> = match s.get_ref() {
        Seeds::Text(t) => match t.split_once("..") {
            Some((a, b)) => {
                let (a, b) = match (a.trim().parse::<i64>(), b.trim().parse::<i64>()) {
                    (Ok(a), Ok(b)) => (a, b),
                    _ => return Err(bad(format!("`{t}`: expected a range \"a..b\" of whole numbers"))),
                };
                if a > b {
                    return Err(bad(format!(
                        "`{t}` is an empty range (the first seed is above the last)"
                    )));
                }
                (a..=b).collect()
            }
            None => t
                .split(',')
                .map(|x| x.trim().parse::<i64>())
                .collect::<std::result::Result<_, _>>()
                .map_err(|_| bad(format!("`{t}`: expected a range \"a..b\" or a list \"1,2,7\"")))?,
        },
        Seeds::List(v) => v.clone(),
    };
    if v.is_empty() {
        return Err(bad("the list is empty".into()));
    }
    let mut out: Vec<u64> = Vec::new();
    for x in v {
        let x = u64::try_from(x).map_err(|_| bad(format!("{x}: a seed is a whole number ≥ 0")))?;
        if out.contains(&x) {
            return Err(bad(format!("seed {x} is listed twice")));
        }
        out.push(x);
    }
    Ok(out)
}

/// Checks a `trackers` list: known, distinct names, at least one.
fn parse_trackers(
    t: &Spanned<Vec<Spanned<String>>>,
    err: &dyn Fn(Range<usize>, String) -> Error,
) -> Result<Vec<TrackerKind>> {
    let field = "trackers";
    if t.get_ref().is_empty() {
        return Err(err(t.span(), format!("{field}: the list is empty")));
    }
    let mut out = Vec::new();
    for name in t.get_ref() {
        let k = TrackerKind::parse(name.get_ref()).ok_or_else(|| {
            err(
                name.span(),
                format!(
                    "{field}: unknown tracker `{}` (known: {})",
                    name.get_ref(),
                    TrackerKind::names()
                ),
            )
        })?;
        if out.contains(&k) {
            return Err(err(
                name.span(),
                format!("{field}: `{}` is listed twice", name.get_ref()),
            ));
        }
        out.push(k);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(s: &str) -> Table {
        toml::from_str(s).unwrap()
    }

    #[test]
    fn deep_merge_against_hand_written_expectations() {
        let mut base = table(
            r#"
            fps = 25.0
            [subject]
            markers = "paper15"
            scale = 1.0
            [rig]
            kind = "ring"
            count = 8
            radius = 4.5
            image = [640, 480]
            [sensor]
            noise_px = 1.0
            "#,
        );
        let over = table(
            r#"
            fps = 50
            subject = { scale = 1.1, limb_length_pct = 3.0 }
            sensor = { noise_px = [0.5, 1.5] }
            rig = { kind = "ring", image = [320, 240] }
            motion = { kind = "dance" }
            "#,
        );
        deep_merge(&mut base, &over);
        let want = table(
            r#"
            fps = 50
            [subject]
            markers = "paper15"
            scale = 1.1
            limb_length_pct = 3.0
            [rig]
            kind = "ring"
            count = 8
            radius = 4.5
            image = [320, 240]
            [sensor]
            noise_px = [0.5, 1.5]
            [motion]
            kind = "dance"
            "#,
        );
        assert_eq!(base, want);
        // A different `kind` replaces the table whole; a value replaces a table and back.
        let mut base = table("[rig]\nkind = \"random\"\ncount = 4\nlayout = \"ring\"\n[a]\nx = 1\n");
        deep_merge(
            &mut base,
            &table("rig = { kind = \"pair\", radius = 4.5 }\na = 3\nb = { y = 2 }\n"),
        );
        assert_eq!(base, table("a = 3\n[rig]\nkind = \"pair\"\nradius = 4.5\n[b]\ny = 2\n"));
    }

    #[test]
    fn render_gives_one_path_per_line() {
        let t = table("fps = 25.0\n\"odd key\" = 1\n[subject]\nmarkers = \"a\"\n[rig]\nkind = \"pair\"\n[rig.extra]\nz = [1, 2]\n");
        let (text, paths) = render(&t);
        assert_eq!(toml::from_str::<Table>(&text).unwrap(), t);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), paths.len());
        let at = |p: &str| lines[paths.iter().position(|x| x == p).unwrap()];
        assert_eq!(at("subject.markers"), "markers = \"a\"");
        assert_eq!(at("rig.extra"), "[rig.extra]");
        assert_eq!(at("rig.extra.z"), "z = [1, 2]");
        assert_eq!(at("odd key"), "\"odd key\" = 1");
    }

    #[test]
    fn span_tables_hold_every_key_and_line() {
        let text = "[set]\nrig = { kind = \"pair\", radius = 4.5 }\n[set.subject]\nscale = 1.1\nwhen = 1979-05-27\n[set.a.b]\nc = 1\n";
        #[derive(Deserialize)]
        struct W {
            set: SpanTable,
        }
        let w: W = toml::from_str(text).unwrap();
        let mut paths = Vec::new();
        w.set.paths("", &mut paths);
        let lines: Vec<(String, usize)> = paths.into_iter().map(|(p, o)| (p, line_of(text, o))).collect();
        let line = |p: &str| lines.iter().find(|(x, _)| x == p).map(|x| x.1);
        assert_eq!(line("rig"), Some(2));
        assert_eq!(line("rig.radius"), Some(2));
        assert_eq!(line("subject.scale"), Some(4));
        // `a` is implicit (no header of its own): it takes the line of its first entry.
        assert_eq!(line("a.b"), Some(6));
        assert_eq!(line("a"), Some(6));
        assert_eq!(line("a.b.c"), Some(7));
        let t = w.set.to_table();
        assert_eq!(t["subject"]["scale"].as_float(), Some(1.1));
        assert!(t["subject"]["when"].as_datetime().is_some());
    }
}
