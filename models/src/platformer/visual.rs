//! What the explorer shows of a learned scorer: per-action score heatmaps and
//! the greedy-action map of a frame (the paper's Fig. 3c), and the object
//! grid of the appendix (the agent placed in the 8 positions around an
//! object, scored per action).

use crate::error::Result;
use crate::platformer::net::ScoreCnnParams;
use crate::platformer::planner::{FrozenScorer, greedy_actions};
use sap_envs::Invalid;
use sap_envs::level::{self, Format};
use sap_envs::platformer::{
    ACTION_NAMES, OBS, Platformer, PlatformerConfig, PlatformerState, TILE, World,
};
use serde::{Deserialize, Serialize};

/// One-step scores of every action with the agent centred at every pixel of
/// an 84x84 frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScoreMaps {
    pub width: usize,
    pub height: usize,
    pub actions: usize,
    /// `[y][x][action]`, row-major.
    pub scores: Vec<f32>,
}

impl ScoreMaps {
    /// Scores `obs` (`[4, 84, 84]`) with `params`.
    pub fn new(params: &ScoreCnnParams, obs: &[f32]) -> Result<Self> {
        params.validate()?;
        let mut s = FrozenScorer::new(params);
        s.set_frame(obs);
        let actions = params.config.actions;
        Ok(Self {
            width: OBS,
            height: OBS,
            actions,
            scores: s.score_map(actions),
        })
    }

    /// The heatmap of one action, `[y][x]`.
    pub fn action(&self, a: usize) -> Vec<f32> {
        self.scores
            .iter()
            .skip(a.min(self.actions - 1))
            .step_by(self.actions)
            .copied()
            .collect()
    }

    /// The action with the highest one-step score at every pixel (ties to the lower).
    pub fn greedy(&self) -> Vec<u8> {
        greedy_actions(&self.scores, self.actions)
    }
}

/// Objects of the appendix figure.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Object {
    Koopa,
    Goomba,
    Pipe,
    Ground,
    PitEdge,
}

impl Object {
    pub const ALL: [Object; 5] = [
        Object::Koopa,
        Object::Goomba,
        Object::Pipe,
        Object::Ground,
        Object::PitEdge,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Object::Koopa => "koopa",
            Object::Goomba => "goomba",
            Object::Pipe => "pipe",
            Object::Ground => "ground",
            Object::PitEdge => "pit-edge",
        }
    }

    pub fn parse(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|o| o.name() == name)
    }

    /// Column of the object in its scene (the player starts far to its left).
    const COLUMN: usize = 9;
    /// Tile row of a koopa, a goomba or a pipe's body: high enough that in
    /// all 8 positions every sub-region of the agent lies inside the frame.
    /// Lower, the bottom row's crops run past the frame's edge, which the
    /// scorer reads as falling off the screen whatever the object.
    const SKY_ROW: usize = 8;

    /// A short canonical level with this object at [`Self::COLUMN`]: the
    /// object alone on the sky (the appendix's "pre-extracted" objects), or
    /// for the ground and the pit edge, the ground.
    fn layout(self) -> String {
        let (w, c) = (20, Self::COLUMN);
        let (mut rows, r) = (vec![vec!['-'; w]; 14], Self::SKY_ROW);
        let ground = if matches!(self, Object::Ground | Object::PitEdge) {
            w
        } else {
            // The start needs ground; it stays outside the object's neighbourhood.
            3
        };
        for row in rows.iter_mut().skip(12) {
            row[..ground].fill('X');
        }
        rows[11][1] = 'M';
        match self {
            Object::Koopa => rows[r][c] = 'k',
            Object::Goomba => rows[r][c] = 'g',
            Object::Pipe => {
                rows[r - 1][c] = '<';
                rows[r - 1][c + 1] = '>';
                rows[r][c] = '[';
                rows[r][c + 1] = ']';
            }
            Object::Ground => {}
            Object::PitEdge => {
                for row in rows.iter_mut().skip(12) {
                    row[c + 1..c + 4].fill('-');
                }
            }
        }
        let mut text = String::from("; sap-level 1\n; theme: overground\n");
        for r in rows {
            text.extend(r);
            text.push('\n');
        }
        text
    }

    /// The object's scene (one frame in, so enemies have appeared) and the
    /// object's centre in the observation's pixels. Nothing stands on the
    /// ground the scene may lack: only this one frame is drawn.
    pub fn scene(self) -> Result<(Platformer, PlatformerState, (i32, i32))> {
        let lvl = level::parse(&self.layout(), self.name(), Some(Format::Canonical))
            .map_err(|p| Invalid(p[0].to_string()))?;
        let env = Platformer::new(lvl, PlatformerConfig::default())?;
        let mut state = env.start_state(0);
        env.frame(&mut state.world, Default::default());
        let centre = self.centre(&env, &state.world);
        Ok((env, state, centre))
    }

    fn centre(self, env: &Platformer, world: &World) -> (i32, i32) {
        let sub = sap_envs::platformer::SUB;
        let h = env.layout().level.height as i32;
        let (c, r) = (Self::COLUMN as i32, Self::SKY_ROW as i32);
        // The tile row of the ground's top and the pixel centre of a tile.
        let tile = |col: i32, row: i32| (col * TILE + TILE / 2, row * TILE + TILE / 2);
        let (x, y) = match self {
            Object::Koopa | Object::Goomba => world
                .entities
                .first()
                .map(|e| (e.x / sub + TILE / 2, e.y / sub + TILE / 2))
                .unwrap_or(tile(c, r)),
            Object::Pipe => (c * TILE + TILE, (r - 1) * TILE + TILE),
            Object::Ground => tile(c, h - 2),
            Object::PitEdge => tile(c, h - 2),
        };
        env.obs_point(world, x, y)
    }
}

/// Offsets of the agent from the object, in sub-regions, row by row
/// without the centre: index 3 is "just left of the object".
pub const AROUND: [(i32, i32); 8] = [
    (-1, -1),
    (0, -1),
    (1, -1),
    (-1, 0),
    (1, 0),
    (-1, 1),
    (0, 1),
    (1, 1),
];

/// The agent's one-step score in the 8 positions around an object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectGrid {
    pub object: Object,
    /// The object's centre in the scene, observation pixels.
    pub centre: (i32, i32),
    /// `scores[action][k]` with the agent at `centre + 12 * AROUND[k]`.
    pub scores: Vec<Vec<f32>>,
    pub action_names: Vec<String>,
    /// The scene the agent was placed on, `[4, 84, 84]`.
    pub obs: Vec<f32>,
}

impl ObjectGrid {
    pub fn new(params: &ScoreCnnParams, object: Object) -> Result<Self> {
        params.validate()?;
        let (env, state, centre) = object.scene()?;
        let obs = env.scene_observation(&state.world).data;
        let mut s = FrozenScorer::new(params);
        s.set_frame(&obs);
        let actions = params.config.actions;
        let block = 12;
        let mut scores = vec![vec![0.0; AROUND.len()]; actions];
        for (k, (dx, dy)) in AROUND.into_iter().enumerate() {
            let per_region = s.region_scores(centre.0 + dx * block, centre.1 + dy * block, actions);
            for (a, r) in per_region.iter().enumerate() {
                scores[a][k] = r.iter().sum();
            }
        }
        Ok(Self {
            object,
            centre,
            scores,
            action_names: ACTION_NAMES.iter().map(|s| s.to_string()).collect(),
            obs,
        })
    }

    /// The position (index into [`AROUND`]) where `action` scores lowest.
    pub fn lowest(&self, action: usize) -> usize {
        let row = &self.scores[action];
        (0..row.len())
            .min_by(|&a, &b| row[a].total_cmp(&row[b]))
            .unwrap_or(0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::platformer::net::{ScoreCnnConfig, ScoreCnnParams};

    #[test]
    fn object_scenes_put_the_object_where_the_grid_looks() {
        for o in Object::ALL {
            let (env, state, (x, y)) = o.scene().expect("scene");
            assert!(
                (20..64).contains(&x) && (40..84).contains(&y),
                "{o:?} at ({x},{y})"
            );
            if !matches!(o, Object::Ground | Object::PitEdge) {
                // Agent 12 px from the centre, its sub-regions up to 18 px further.
                let reach = 12 + 18;
                assert!(
                    x - reach >= 0
                        && y - reach >= 0
                        && x + reach <= OBS as i32
                        && y + reach <= OBS as i32,
                    "{o:?} at ({x},{y}): some crops leave the frame"
                );
            }
            let obs = env.scene_observation(&state.world).data;
            let newest = &obs[3 * OBS * OBS..];
            // The object is drawn around its centre: not all sky there.
            let sky = newest[10 * OBS + 10];
            let near = (y - 2..=y + 2)
                .flat_map(|v| (x - 2..=x + 2).map(move |u| (u, v)))
                .filter(|&(u, v)| newest[v as usize * OBS + u as usize] != sky)
                .count();
            assert!(near >= 5, "{o:?} is drawn at its centre ({near} pixels)");
            // The player is not in the scene: its start column looks like the sky.
            let (px, py) = env.obs_position(&state.world);
            assert_eq!(
                newest[py as usize * OBS + px as usize],
                sky,
                "{o:?}: no player"
            );
            assert_eq!(Object::parse(o.name()), Some(o));
        }
        let (_, s, _) = Object::Koopa.scene().expect("scene");
        assert_eq!(s.world.entities.len(), 1, "the koopa has appeared");
    }

    #[test]
    fn grid_and_maps_read_the_same_scores() {
        let p = ScoreCnnParams::init(&ScoreCnnConfig::default(), 3);
        let g = ObjectGrid::new(&p, Object::Goomba).expect("grid");
        let maps = ScoreMaps::new(&p, &g.obs).expect("maps");
        for (k, (dx, dy)) in AROUND.into_iter().enumerate() {
            let (x, y) = (g.centre.0 + 12 * dx, g.centre.1 + 12 * dy);
            for a in 0..5 {
                let m = maps.action(a)[y as usize * OBS + x as usize];
                assert!(
                    (m - g.scores[a][k]).abs() < 1e-4,
                    "{m} vs {}",
                    g.scores[a][k]
                );
            }
        }
        let greedy = maps.greedy();
        assert_eq!(greedy.len(), OBS * OBS);
        for (i, &a) in greedy.iter().enumerate() {
            let s = &maps.scores[i * 5..i * 5 + 5];
            assert!(s.iter().all(|&v| v <= s[a as usize]));
        }
        assert_eq!(
            g.scores[1][g.lowest(1)],
            g.scores[1].iter().copied().fold(f32::INFINITY, f32::min)
        );
    }
}
