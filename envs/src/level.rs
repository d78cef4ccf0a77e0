//! Level layouts as text: the one parser, validator and printer.
//!
//! Reads the three legends of the real Super Mario Bros layouts (VGLC
//! "Processed", VGLC "Multi-layer" structural, Mario-AI-Framework; see
//! `../shared/levels/README.md`) and our own canonical format, into one
//! [`Level`]: a grid of [`Cell`]s, each a terrain [`Tile`] or a [`Thing`]
//! standing on empty space, one glyph per 16x16 tile. What each tile and thing
//! *does* is the engine's business; this module only says what is where.
//!
//! Format detection (or pass a [`Format`]): text starting with
//! [`CANONICAL_HEADER`] is canonical; 16 rows is Mario-AI-Framework (its files
//! have one extra empty row on top and one extra ground row at the bottom,
//! which the parser drops, so a level reads the same in every legend);
//! otherwise a bottom row with `#` is VGLC Multi-layer, else VGLC Processed.
//!
//! Stand-ins where a legend is vaguer than the engine needs, documented here:
//! VGLC Processed `E` (any enemy) reads as a goomba, `?` (full question block)
//! as a coin question block and `Q` (empty question block) as a used block;
//! Multi-layer `t` (turtle) reads as a green koopa. Mario-AI-Framework `t`/`T`
//! pipes take their shape from neighbouring pipe glyphs (the leftmost column of
//! a run is the left half, the topmost row the mouth) and `T` puts a piranha
//! plant above the mouth; stacked `*` cannons have their top at the highest `*`.

use serde::{Deserialize, Serialize};
use std::fmt;

/// First line of the canonical format.
pub const CANONICAL_HEADER: &str = "; sap-level 1";
/// Bounds on a level, in tiles (the longest real level, 8-1, is 373 wide).
pub const MAX_WIDTH: usize = 2048;
pub const MAX_HEIGHT: usize = 32;
/// Most problems reported per file.
pub const MAX_PROBLEMS: usize = 20;
/// Column of the start when a layout does not mark one (gym-super-mario-bros
/// starts 1-1 at `x_pos` 40, in tile column 2).
pub const DEFAULT_START_COLUMN: usize = 2;

/// Terrain, one per tile.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Tile {
    Empty,
    Ground,
    /// Solid block of stairs and pyramids.
    Block,
    Brick,
    BrickCoin,
    BrickCoins,
    BrickPowerup,
    BrickOneUp,
    BrickStar,
    BrickVine,
    QuestionCoin,
    QuestionPowerup,
    HiddenCoin,
    HiddenOneUp,
    /// An already used (empty) block.
    Used,
    Coin,
    PipeTopLeft,
    PipeTopRight,
    PipeLeft,
    PipeRight,
    /// Pipes hanging from the ceiling: the mouth is their lowest row.
    PipeDownMouthLeft,
    PipeDownMouthRight,
    PipeDownLeft,
    PipeDownRight,
    CannonTop,
    CannonBody,
    /// Jump-through platform.
    Platform,
    /// Passable decoration behind platforms.
    Background,
    Flagpole,
    SpringTop,
    SpringBottom,
}

/// Things standing on an empty tile: the agent's start, the exit, enemies, lifts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Thing {
    Start,
    Exit,
    Goomba,
    WingedGoomba,
    GreenKoopa,
    WingedGreenKoopa,
    RedKoopa,
    WingedRedKoopa,
    Spiky,
    WingedSpiky,
    HammerBro,
    Lakitu,
    Piranha,
    PiranhaDown,
    LiftHorizontal,
    LiftVertical,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Cell {
    Tile(Tile),
    Thing(Thing),
}

impl Cell {
    pub const EMPTY: Cell = Cell::Tile(Tile::Empty);

    pub fn tile(self) -> Tile {
        match self {
            Cell::Tile(t) => t,
            Cell::Thing(_) => Tile::Empty,
        }
    }
}

impl Tile {
    /// Whether the tile can be stood on from above.
    pub fn supports(self) -> bool {
        !matches!(
            self,
            Tile::Empty
                | Tile::Coin
                | Tile::Background
                | Tile::Flagpole
                | Tile::HiddenCoin
                | Tile::HiddenOneUp
        )
    }
}

/// Visual theme the renderer uses (a test level can look unlike the training level).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Theme {
    #[default]
    Overground,
    Underground,
    Castle,
}

impl Theme {
    pub fn name(self) -> &'static str {
        match self {
            Theme::Overground => "overground",
            Theme::Underground => "underground",
            Theme::Castle => "castle",
        }
    }

    fn parse(s: &str) -> Option<Self> {
        [Theme::Overground, Theme::Underground, Theme::Castle]
            .into_iter()
            .find(|t| t.name() == s)
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Format {
    Canonical,
    VglcProcessed,
    VglcMultiLayer,
    MarioAi,
}

impl Format {
    /// The format's name for people.
    pub fn name(self) -> &'static str {
        match self {
            Format::Canonical => "canonical",
            Format::VglcProcessed => "VGLC Processed",
            Format::VglcMultiLayer => "VGLC Multi-layer",
            Format::MarioAi => "Mario-AI-Framework",
        }
    }
}

/// A parsed, validated level. Row 0 is the top.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Level {
    pub name: String,
    pub theme: Theme,
    pub width: usize,
    pub height: usize,
    /// `height x width`, row-major.
    pub cells: Vec<Cell>,
}

/// A problem with a layout, at a 1-based line and column of its text.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Problem {
    pub line: usize,
    pub col: usize,
    pub message: String,
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}: {}", self.line, self.col, self.message)
    }
}

fn problem(line: usize, col: usize, message: impl Into<String>) -> Problem {
    Problem {
        line,
        col,
        message: message.into(),
    }
}

/// Glyphs that mean the same in the canonical, VGLC Processed and
/// Mario-AI-Framework legends.
const SHARED: &[(char, Cell)] = {
    use Cell::Tile as T;
    &[
        ('-', T(Tile::Empty)),
        ('X', T(Tile::Ground)),
        ('S', T(Tile::Brick)),
        ('o', T(Tile::Coin)),
        ('<', T(Tile::PipeTopLeft)),
        ('>', T(Tile::PipeTopRight)),
        ('[', T(Tile::PipeLeft)),
        (']', T(Tile::PipeRight)),
        ('B', T(Tile::CannonTop)),
        ('b', T(Tile::CannonBody)),
    ]
};

/// The canonical glyphs besides [`SHARED`], used to print and to read our own format.
const CANONICAL: &[(char, Cell)] = {
    use Cell::{Thing as H, Tile as T};
    &[
        ('#', T(Tile::Block)),
        ('C', T(Tile::BrickCoin)),
        ('O', T(Tile::BrickCoins)),
        ('U', T(Tile::BrickPowerup)),
        ('L', T(Tile::BrickOneUp)),
        ('*', T(Tile::BrickStar)),
        ('V', T(Tile::BrickVine)),
        ('?', T(Tile::QuestionCoin)),
        ('@', T(Tile::QuestionPowerup)),
        ('2', T(Tile::HiddenCoin)),
        ('1', T(Tile::HiddenOneUp)),
        ('D', T(Tile::Used)),
        ('(', T(Tile::PipeDownMouthLeft)),
        (')', T(Tile::PipeDownMouthRight)),
        ('{', T(Tile::PipeDownLeft)),
        ('}', T(Tile::PipeDownRight)),
        ('%', T(Tile::Platform)),
        ('|', T(Tile::Background)),
        ('!', T(Tile::Flagpole)),
        ('J', T(Tile::SpringTop)),
        ('j', T(Tile::SpringBottom)),
        ('M', H(Thing::Start)),
        ('F', H(Thing::Exit)),
        ('g', H(Thing::Goomba)),
        ('G', H(Thing::WingedGoomba)),
        ('k', H(Thing::GreenKoopa)),
        ('K', H(Thing::WingedGreenKoopa)),
        ('r', H(Thing::RedKoopa)),
        ('R', H(Thing::WingedRedKoopa)),
        ('y', H(Thing::Spiky)),
        ('Y', H(Thing::WingedSpiky)),
        ('h', H(Thing::HammerBro)),
        ('l', H(Thing::Lakitu)),
        ('p', H(Thing::Piranha)),
        ('P', H(Thing::PiranhaDown)),
        ('=', H(Thing::LiftHorizontal)),
        ('I', H(Thing::LiftVertical)),
    ]
};

const PROCESSED: &[(char, Cell)] = {
    use Cell::{Thing as H, Tile as T};
    &[
        ('?', T(Tile::QuestionCoin)),
        ('Q', T(Tile::Used)),
        ('E', H(Thing::Goomba)),
    ]
};

const MULTI_LAYER: &[(char, Cell)] = {
    use Cell::{Thing as H, Tile as T};
    &[
        ('-', T(Tile::Empty)),
        ('#', T(Tile::Ground)),
        ('B', T(Tile::Brick)),
        ('?', T(Tile::QuestionCoin)),
        ('M', T(Tile::QuestionPowerup)),
        ('+', T(Tile::BrickOneUp)),
        ('O', T(Tile::BrickCoins)),
        ('*', T(Tile::BrickStar)),
        ('H', T(Tile::BrickVine)),
        ('|', T(Tile::Flagpole)),
        ('o', T(Tile::Coin)),
        ('g', H(Thing::Goomba)),
        ('k', H(Thing::GreenKoopa)),
        ('K', H(Thing::WingedGreenKoopa)),
        ('t', H(Thing::GreenKoopa)),
        ('h', H(Thing::HammerBro)),
        ('l', H(Thing::Lakitu)),
        ('V', H(Thing::Piranha)),
        ('X', H(Thing::PiranhaDown)),
        ('[', T(Tile::PipeTopLeft)),
        (']', T(Tile::PipeTopRight)),
        ('p', T(Tile::PipeLeft)),
        ('P', T(Tile::PipeRight)),
        ('{', T(Tile::PipeDownMouthLeft)),
        ('}', T(Tile::PipeDownMouthRight)),
        ('d', T(Tile::PipeDownLeft)),
        ('D', T(Tile::PipeDownRight)),
        ('C', T(Tile::CannonTop)),
        ('c', T(Tile::CannonBody)),
        ('Y', T(Tile::SpringTop)),
        ('y', T(Tile::SpringBottom)),
        ('>', H(Thing::LiftHorizontal)),
        ('v', H(Thing::LiftVertical)),
    ]
};

/// Mario-AI-Framework glyphs that map one to one; `t`, `T` and `*` need their
/// neighbours and are resolved in [`resolve_mario_ai`].
const MARIO_AI: &[(char, Cell)] = {
    use Cell::{Thing as H, Tile as T};
    &[
        ('M', H(Thing::Start)),
        ('F', H(Thing::Exit)),
        ('#', T(Tile::Block)),
        ('%', T(Tile::Platform)),
        ('|', T(Tile::Background)),
        ('C', T(Tile::BrickCoin)),
        ('L', T(Tile::BrickOneUp)),
        ('U', T(Tile::BrickPowerup)),
        ('@', T(Tile::QuestionPowerup)),
        ('?', T(Tile::QuestionPowerup)),
        ('!', T(Tile::QuestionCoin)),
        ('Q', T(Tile::QuestionCoin)),
        ('1', T(Tile::HiddenOneUp)),
        ('2', T(Tile::HiddenCoin)),
        ('D', T(Tile::Used)),
        ('g', H(Thing::Goomba)),
        ('E', H(Thing::Goomba)),
        ('G', H(Thing::WingedGoomba)),
        ('k', H(Thing::GreenKoopa)),
        ('K', H(Thing::WingedGreenKoopa)),
        ('r', H(Thing::RedKoopa)),
        ('R', H(Thing::WingedRedKoopa)),
        ('y', H(Thing::Spiky)),
        ('Y', H(Thing::WingedSpiky)),
    ]
};

/// Placeholder cells for the Mario-AI glyphs resolved from their neighbours.
const MARIO_AI_PIPE: Cell = Cell::Tile(Tile::PipeLeft);
const MARIO_AI_FLOWER_PIPE: Cell = Cell::Tile(Tile::PipeRight);
const MARIO_AI_CANNON: Cell = Cell::Tile(Tile::CannonBody);

type Legend = &'static [(char, Cell)];

/// A format's glyph table: its own entries, then the shared ones it uses.
fn legend(format: Format) -> impl Iterator<Item = &'static (char, Cell)> {
    let (own, shared): (Legend, Legend) = match format {
        Format::Canonical => (CANONICAL, SHARED),
        Format::VglcProcessed => (PROCESSED, SHARED),
        Format::VglcMultiLayer => (MULTI_LAYER, &[]),
        Format::MarioAi => (MARIO_AI, SHARED),
    };
    own.iter().chain(shared)
}

/// Guesses the format of `text` (see the module docs).
pub fn detect(text: &str) -> Format {
    if text.starts_with(CANONICAL_HEADER) {
        return Format::Canonical;
    }
    let rows: Vec<&str> = text.lines().filter(|l| !l.is_empty()).collect();
    if rows.len() == 16 {
        Format::MarioAi
    } else if rows.last().is_some_and(|r| r.contains('#')) {
        Format::VglcMultiLayer
    } else {
        Format::VglcProcessed
    }
}

/// Parses and validates a level; `name` is used unless the text names itself.
/// Every problem found (up to [`MAX_PROBLEMS`]) is returned, with its position.
pub fn parse(text: &str, name: &str, format: Option<Format>) -> Result<Level, Vec<Problem>> {
    let format = format.unwrap_or_else(|| detect(text));
    let mut problems = Vec::new();
    let mut name = name.to_string();
    let mut theme = Theme::default();
    // (line number, row text) of the grid.
    let mut rows: Vec<(usize, &str)> = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line_no = i + 1;
        let line = line.strip_suffix('\r').unwrap_or(line);
        if format == Format::Canonical && line.starts_with(';') {
            if let Some((key, value)) = line.trim_start_matches(';').split_once(':') {
                match key.trim() {
                    "name" => name = value.trim().to_string(),
                    "theme" => match Theme::parse(value.trim()) {
                        Some(t) => theme = t,
                        None if problems.len() >= MAX_PROBLEMS => {}
                        None => problems.push(problem(
                            line_no,
                            1,
                            format!("unknown theme `{}`", value.trim()),
                        )),
                    },
                    _ => {}
                }
            }
            continue;
        }
        if line.is_empty() {
            continue;
        }
        rows.push((line_no, line));
    }
    if rows.is_empty() {
        return Err(vec![problem(1, 1, "empty level: no rows of tiles")]);
    }
    if format == Format::MarioAi {
        normalise_mario_ai(&mut rows);
    }
    let width = rows[0].1.chars().count();
    if rows.len() > MAX_HEIGHT {
        problems.push(problem(
            rows[MAX_HEIGHT].0,
            1,
            format!("level is {} rows high; at most {MAX_HEIGHT}", rows.len()),
        ));
    }
    if width > MAX_WIDTH {
        problems.push(problem(
            rows[0].0,
            MAX_WIDTH + 1,
            format!("level is {width} columns wide; at most {MAX_WIDTH}"),
        ));
    }
    if !problems.is_empty() {
        // The header's problems may already fill the cap.
        problems.truncate(MAX_PROBLEMS);
        return Err(problems);
    }
    let mut cells = Vec::with_capacity(rows.len() * width);
    // Each unknown glyph is one problem, at its first place, with its count:
    // a text in another format has the same few glyphs everywhere.
    let mut unknown: Vec<(char, usize, usize)> = Vec::new();
    for &(line_no, row) in &rows {
        let len = row.chars().count();
        if len != width {
            problems.push(problem(
                line_no,
                len.min(width) + 1,
                format!("ragged row: {len} columns, the first row has {width}"),
            ));
        }
        for (c, glyph) in row
            .chars()
            .chain(std::iter::repeat('-'))
            .take(width)
            .enumerate()
        {
            let cell = match (format, glyph) {
                (Format::MarioAi, 't') => Some(MARIO_AI_PIPE),
                (Format::MarioAi, 'T') => Some(MARIO_AI_FLOWER_PIPE),
                (Format::MarioAi, '*') => Some(MARIO_AI_CANNON),
                _ => legend(format)
                    .find(|(g, _)| *g == glyph)
                    .map(|&(_, cell)| cell),
            };
            match cell {
                Some(cell) => cells.push(cell),
                None => {
                    match unknown.iter_mut().find(|(g, _, _)| *g == glyph) {
                        Some((_, _, seen)) => *seen += 1,
                        None => {
                            unknown.push((glyph, problems.len(), 1));
                            problems.push(problem(
                                line_no,
                                c + 1,
                                format!("unknown glyph {glyph:?} in the {} format", format.name()),
                            ));
                        }
                    }
                    cells.push(Cell::EMPTY);
                }
            }
        }
        if problems.len() >= MAX_PROBLEMS {
            break;
        }
    }
    for &(_, at, seen) in &unknown {
        if seen > 1 && at < problems.len() {
            let more = seen - 1;
            problems[at].message += &format!(" ({more} more in the text)");
        }
    }
    if !problems.is_empty() {
        problems.truncate(MAX_PROBLEMS);
        return Err(problems);
    }
    let height = rows.len();
    if format == Format::MarioAi {
        resolve_mario_ai(&mut cells, width, height, &rows);
    }
    let level = Level {
        name,
        theme,
        width,
        height,
        cells,
    };
    let line_of = |r: usize| rows[r].0;
    validate(&level).map_err(|(r, c, m)| vec![problem(line_of(r), c + 1, m)])?;
    Ok(level)
}

/// Mario-AI-Framework files are VGLC's 14 rows plus an empty row on top and a
/// second ground row at the bottom; dropping those (when they are just that)
/// gives a level the same geometry, and `y_pos`, as its VGLC twin.
fn normalise_mario_ai(rows: &mut Vec<(usize, &str)>) {
    if rows.len() != 16 {
        return;
    }
    if rows[0].1.chars().all(|c| c == '-') {
        rows.remove(0);
    }
    let n = rows.len();
    if rows[n - 1].1 == rows[n - 2].1 {
        rows.pop();
    }
}

/// Gives Mario-AI-Framework pipes and cannons their shape from their neighbours.
fn resolve_mario_ai(cells: &mut [Cell], width: usize, height: usize, rows: &[(usize, &str)]) {
    let glyph = |r: usize, c: usize| rows[r].1.chars().nth(c).unwrap_or('-');
    let is_pipe = |r: usize, c: usize| matches!(glyph(r, c), 't' | 'T');
    let mut flowers = Vec::new();
    for r in 0..height {
        for c in 0..width {
            let i = r * width + c;
            match glyph(r, c) {
                't' | 'T' => {
                    // Runs of pipe columns pair up from the left: even offsets are left halves.
                    let run_start = (0..=c)
                        .rev()
                        .take_while(|&x| is_pipe(r, x))
                        .last()
                        .unwrap_or(c);
                    let left = (c - run_start) % 2 == 0;
                    let top = r == 0 || !is_pipe(r - 1, c);
                    cells[i] = Cell::Tile(match (top, left) {
                        (true, true) => Tile::PipeTopLeft,
                        (true, false) => Tile::PipeTopRight,
                        (false, true) => Tile::PipeLeft,
                        (false, false) => Tile::PipeRight,
                    });
                    if top && left && r > 0 && glyph(r, c) == 'T' {
                        flowers.push((r - 1) * width + c);
                    }
                }
                '*' => {
                    let top = r == 0 || glyph(r - 1, c) != '*';
                    cells[i] = Cell::Tile(if top {
                        Tile::CannonTop
                    } else {
                        Tile::CannonBody
                    });
                }
                _ => {}
            }
        }
    }
    for i in flowers {
        if cells[i] == Cell::EMPTY {
            cells[i] = Cell::Thing(Thing::Piranha);
        }
    }
}

/// Level-wide checks; errors as `(row, col, message)` (0-based).
fn validate(level: &Level) -> Result<(), (usize, usize, String)> {
    let starts: Vec<usize> = (0..level.cells.len())
        .filter(|&i| level.cells[i] == Cell::Thing(Thing::Start))
        .collect();
    if starts.len() > 1 {
        let i = starts[1];
        return Err((
            i / level.width,
            i % level.width,
            "more than one start `M`".into(),
        ));
    }
    let (row, col) = level.start();
    if !(row + 1..level.height).any(|r| level.at(r, col).tile().supports()) {
        return Err((
            row,
            col,
            format!("no ground under the start (column {})", col + 1),
        ));
    }
    Ok(())
}

impl Level {
    pub fn at(&self, row: usize, col: usize) -> Cell {
        self.cells[row * self.width + col]
    }

    /// Where the agent starts: the `Start` mark, or else in column
    /// [`DEFAULT_START_COLUMN`] just above its highest supporting tile.
    pub fn start(&self) -> (usize, usize) {
        if let Some(i) = self
            .cells
            .iter()
            .position(|&c| c == Cell::Thing(Thing::Start))
        {
            return (i / self.width, i % self.width);
        }
        let col = DEFAULT_START_COLUMN.min(self.width - 1);
        let ground = (0..self.height)
            .find(|&r| self.at(r, col).tile().supports())
            .unwrap_or(self.height);
        (ground.saturating_sub(1), col)
    }

    /// Prints the canonical format; [`parse`] reads it back to an equal level.
    pub fn to_canonical(&self) -> String {
        let glyph = |cell: Cell| {
            legend(Format::Canonical)
                .find(|(_, c)| *c == cell)
                .map_or('-', |&(g, _)| g)
        };
        let mut out = format!(
            "{CANONICAL_HEADER}\n; name: {}\n; theme: {}\n",
            self.name.replace('\n', " "),
            self.theme.name()
        );
        for row in self.cells.chunks(self.width) {
            out.extend(row.iter().map(|&c| glyph(c)));
            out.push('\n');
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng as _;

    #[test]
    fn header_problems_are_capped_too() {
        let text = format!(
            "{CANONICAL_HEADER}\n{}--\nXX\n",
            "; theme: nowhere\n".repeat(500)
        );
        let p = parse(&text, "t", None).expect_err("unknown themes");
        assert_eq!(p.len(), MAX_PROBLEMS);
    }

    #[test]
    fn mario_ai_pipes_and_flowers_take_their_shape() {
        let text = "----\n-tt-\n-tt-\nXXXX\n";
        let l = parse(text, "p", Some(Format::MarioAi)).expect("valid");
        assert_eq!(l.at(1, 1), Cell::Tile(Tile::PipeTopLeft));
        assert_eq!(l.at(1, 2), Cell::Tile(Tile::PipeTopRight));
        assert_eq!(l.at(2, 2), Cell::Tile(Tile::PipeRight));
        let l = parse("----\n-TT-\n-TT-\nXXXX\n", "p", Some(Format::MarioAi)).expect("valid");
        assert_eq!(l.at(0, 1), Cell::Thing(Thing::Piranha));
        let l = parse("-*--\n-*--\nXXXX\n", "c", Some(Format::MarioAi)).expect("valid");
        assert_eq!(
            (l.at(0, 1), l.at(1, 1)),
            (Cell::Tile(Tile::CannonTop), Cell::Tile(Tile::CannonBody))
        );
    }

    #[test]
    fn problems_carry_line_and_column() {
        let e = parse("----\n---\nXXXX\n", "r", None).expect_err("ragged");
        assert_eq!(
            e[0].to_string(),
            "2:4: ragged row: 3 columns, the first row has 4"
        );
        let e = parse("--&-\nXXXX\n", "g", Some(Format::VglcProcessed)).expect_err("glyph");
        assert_eq!(
            e[0].to_string(),
            "1:3: unknown glyph '&' in the VGLC Processed format"
        );
        // A glyph repeated is one problem, at its first place, with its count.
        let e = parse("-&&-\n&XX&\n-%--\n", "g", Some(Format::VglcProcessed)).expect_err("glyphs");
        let lines: Vec<String> = e.iter().map(ToString::to_string).collect();
        assert_eq!(
            lines,
            [
                "1:2: unknown glyph '&' in the VGLC Processed format (3 more in the text)",
                "3:2: unknown glyph '%' in the VGLC Processed format"
            ]
        );
        assert_eq!(
            parse("\n\n", "e", None).expect_err("empty")[0].message,
            "empty level: no rows of tiles"
        );
        let e =
            parse("----\n----\n---X\n", "n", Some(Format::VglcProcessed)).expect_err("no ground");
        assert!(
            e[0].message.contains("no ground under the start"),
            "{:?}",
            e
        );
        let wide = format!("{}\n", "X".repeat(MAX_WIDTH + 1));
        assert!(
            parse(&wide, "w", None).expect_err("wide")[0]
                .message
                .contains("columns wide")
        );
        let e = parse("M--M\nXXXX\n", "m", Some(Format::MarioAi)).expect_err("two starts");
        assert_eq!(e[0].to_string(), "1:4: more than one start `M`");
    }

    #[test]
    fn random_bytes_and_glyph_grids_never_panic() {
        let mut rng = crate::seed::rng(7);
        let glyphs: Vec<char> = "-X#SQ?Ett[]<>|%MFgkKrRyYbBoCLU@!12D*pPV{}dDcvhl\n\r "
            .chars()
            .collect();
        for i in 0..3000 {
            let text: String = if i % 2 == 0 {
                let bytes: Vec<u8> = (0..rng.random_range(0..300))
                    .map(|_| rng.random())
                    .collect();
                String::from_utf8_lossy(&bytes).into_owned()
            } else {
                (0..rng.random_range(0..400))
                    .map(|_| glyphs[rng.random_range(0..glyphs.len())])
                    .collect()
            };
            for format in [
                None,
                Some(Format::MarioAi),
                Some(Format::VglcMultiLayer),
                Some(Format::Canonical),
            ] {
                if let Ok(level) = parse(&text, "f", format) {
                    assert_eq!(parse(&level.to_canonical(), "f", None), Ok(level));
                }
            }
        }
    }

    #[test]
    fn canonical_header_sets_name_and_theme() {
        let text = format!("{CANONICAL_HEADER}\n; name: test level\n; theme: castle\nM-g-\nXXXX\n");
        let l = parse(&text, "ignored", None).expect("valid");
        assert_eq!((l.name.as_str(), l.theme), ("test level", Theme::Castle));
        assert_eq!(l.start(), (0, 0));
        let bad = format!("{CANONICAL_HEADER}\n; theme: lava\n--\nXX\n");
        assert_eq!(
            parse(&bad, "b", None).expect_err("theme")[0].to_string(),
            "2:1: unknown theme `lava`"
        );
    }

    /// Found by coverage-guided fuzzing (`envs/fuzz`): twenty bad themes
    /// filled the cap and a grid too wide added one more.
    #[test]
    fn header_problems_and_a_grid_too_large_stay_within_the_cap() {
        let themes = "; theme: lava\n".repeat(MAX_PROBLEMS + 5);
        let wide = "-".repeat(MAX_WIDTH + 1);
        let text = format!("{CANONICAL_HEADER}\n{themes}{wide}\n");
        let problems = parse(&text, "t", Some(Format::Canonical)).expect_err("too wide");
        assert_eq!(problems.len(), MAX_PROBLEMS);
    }
}
