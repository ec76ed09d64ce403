//! The Rapier side of [`super::RapierEngine`]: body and collider sets holding the grains, and pair detection.
//!
//! Free grains are dynamic bodies with one ball collider each; fixed grains are parentless ball colliders
//! (Rapier counts them as fixed, and its default `ActiveCollisionTypes` never pairs fixed with fixed). Every
//! collider carries its [`GrainId`] in `user_data` and has `solver_groups(InteractionGroups::none())`, so no
//! Rapier solver could ever act on a pair; nothing here integrates anything either: bodies are teleported to
//! granpile's positions right before each detection.
//!
//! Detection returns at least every pair whose AABBs enlarged by prediction / 2 overlap (more: Rapier also
//! fattens its tree leaves by 0.04 length units); the engine filters them in f64. Two ways to get them (see
//! [`Detection`]).

use std::collections::HashSet;

use rapier2d::prelude::{
    BroadPhaseBvh, BroadPhasePairEvent, ColliderBuilder, ColliderHandle, ColliderSet,
    CollisionPipeline, ImpulseJointSet, IntegrationParameters, InteractionGroups, IslandManager,
    MultibodyJointSet, NarrowPhase, RigidBodyBuilder, RigidBodyHandle, RigidBodySet, SoftBodySet,
    Vector,
};
use serde::{Deserialize, Serialize};

use crate::state::{GrainId, Grains};

/// How the Rapier engine finds candidate pairs (the setting `detection` of [`crate::engine::EngineSettings`];
/// the native engine has its own cell list and ignores it). Both give the same trajectories bit for bit.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Detection {
    /// `BroadPhaseBvh::update` driven directly; the pair set is kept from its `AddPair`/`DeletePair` events
    /// (pairs of removed colliders are purged by hand). About twice as fast (see the engine's module docs).
    #[default]
    BroadPhase,
    /// `CollisionPipeline::step`, broad and narrow phase as rapier2d runs them; pairs read from the narrow
    /// phase's contact graph (its f32 manifolds are computed but never read).
    Pipeline,
}

impl Detection {
    /// Whether this is the default (for skipping the field when serialising settings).
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }
}

/// Rapier handles of one grain.
#[derive(Clone, Copy, Debug)]
struct GrainHandles {
    /// The dynamic body of a free grain.
    body: Option<RigidBodyHandle>,
    collider: ColliderHandle,
    /// [`Detection::BroadPhase`]: the collider has its leaf in the broad phase.
    placed: bool,
}

/// Test view of one grain in Rapier: body (translation, linear velocity), collider translation, solver off.
#[cfg(test)]
pub(super) type Inspection = (Option<(Vector, Vector)>, Vector, bool);

/// Collider pair keyed by arena index order.
type HandlePair = (ColliderHandle, ColliderHandle);

fn ordered(a: ColliderHandle, b: ColliderHandle) -> HandlePair {
    if a.into_raw_parts().0 <= b.into_raw_parts().0 {
        (a, b)
    } else {
        (b, a)
    }
}

/// Rapier's sets, pipelines and the grain ↔ collider maps.
pub(super) struct World {
    detection: Detection,
    bodies: RigidBodySet,
    colliders: ColliderSet,
    islands: IslandManager,
    broad_phase: BroadPhaseBvh,
    narrow_phase: NarrowPhase,
    pipeline: CollisionPipeline,
    impulse_joints: ImpulseJointSet,
    multibody_joints: MultibodyJointSet,
    soft_bodies: SoftBodySet,
    /// Handles per grain id (`None` for ids not live).
    handles: Vec<Option<GrainHandles>>,
    /// [`Detection::BroadPhase`]: the broad-phase pairs, from its events.
    pairs: HashSet<HandlePair>,
    /// Grains inserted since the last detection (for [`Detection::BroadPhase`]: their first leaf insertion).
    inserted: Vec<GrainId>,
    /// [`Detection::BroadPhase`]: colliders removed since the last detection (their pairs to purge).
    removed: Vec<ColliderHandle>,
    /// Scratch: colliders passed to the broad phase as modified.
    modified: Vec<ColliderHandle>,
    /// Scratch: broad-phase events.
    events: Vec<BroadPhasePairEvent>,
}

impl World {
    /// An empty world.
    pub(super) fn new(detection: Detection) -> Self {
        Self {
            detection,
            bodies: RigidBodySet::new(),
            colliders: ColliderSet::new(),
            islands: IslandManager::new(),
            broad_phase: BroadPhaseBvh::new(),
            narrow_phase: NarrowPhase::new(),
            pipeline: CollisionPipeline::new(),
            impulse_joints: ImpulseJointSet::new(),
            multibody_joints: MultibodyJointSet::new(),
            soft_bodies: SoftBodySet::new(),
            handles: Vec::new(),
            pairs: HashSet::new(),
            inserted: Vec::new(),
            removed: Vec::new(),
            modified: Vec::new(),
            events: Vec::new(),
        }
    }

    /// A world holding every grain of `g`.
    pub(super) fn with_grains(detection: Detection, g: &Grains) -> Self {
        let mut w = Self::new(detection);
        for s in 0..g.len() {
            w.insert(g, s);
        }
        w
    }

    /// How candidates are found.
    pub(super) fn detection(&self) -> Detection {
        self.detection
    }

    /// Number of Rapier colliders (one per live grain).
    pub(super) fn collider_count(&self) -> usize {
        self.colliders.len()
    }

    /// Number of Rapier bodies (one per live free grain).
    pub(super) fn body_count(&self) -> usize {
        self.bodies.len()
    }

    /// Test access: a grain's body translation and linear velocity (free grains), its collider translation and
    /// whether the collider's solver groups let no pair through.
    #[cfg(test)]
    pub(super) fn inspect(&self, id: GrainId) -> Option<Inspection> {
        let h = self.handles.get(id as usize).copied().flatten()?;
        let body = h
            .body
            .and_then(|b| self.bodies.get(b))
            .map(|b| (b.translation(), b.linvel()));
        let c = self.colliders.get(h.collider)?;
        Some((
            body,
            c.translation(),
            c.solver_groups() == InteractionGroups::none(),
        ))
    }

    /// Adds the grain in `slot` of `g`.
    pub(super) fn insert(&mut self, g: &Grains, slot: usize) {
        let id = g.id[slot];
        let at = Vector::new(g.x[slot] as f32, g.y[slot] as f32);
        let collider = ColliderBuilder::ball(g.radius[slot] as f32)
            .user_data(id as u128)
            .solver_groups(InteractionGroups::none());
        let handles = if g.is_free(slot) {
            let body = self.bodies.insert(
                RigidBodyBuilder::dynamic()
                    .translation(at)
                    .user_data(id as u128),
            );
            let collider =
                self.colliders
                    .insert_with_parent(collider.build(), body, &mut self.bodies);
            GrainHandles {
                body: Some(body),
                collider,
                placed: false,
            }
        } else {
            let collider = self.colliders.insert(collider.translation(at).build());
            GrainHandles {
                body: None,
                collider,
                placed: false,
            }
        };
        self.inserted.push(id);
        let i = id as usize;
        if self.handles.len() <= i {
            self.handles.resize(i + 1, None);
        }
        self.handles[i] = Some(handles);
    }

    /// Removes a grain's body and collider (no-op for an unknown id).
    pub(super) fn remove(&mut self, id: GrainId) {
        let Some(h) = self.handles.get_mut(id as usize).and_then(Option::take) else {
            return;
        };
        match h.body {
            Some(body) => {
                self.bodies.remove(
                    body,
                    &mut self.islands,
                    &mut self.colliders,
                    &mut self.impulse_joints,
                    &mut self.multibody_joints,
                    &mut self.soft_bodies,
                    true,
                );
            }
            None => {
                self.colliders.remove(
                    h.collider,
                    &mut self.islands,
                    &mut self.bodies,
                    &mut self.soft_bodies,
                    false,
                );
            }
        }
        self.inserted.retain(|&i| i != id);
        self.removed.push(h.collider);
    }

    /// Moves every free grain's body to its f64 position rounded to f32 (and, for the direct broad phase,
    /// its collider, and refreshes its broad-phase leaf).
    fn sync(&mut self, g: &Grains, params: &IntegrationParameters) {
        let direct = self.detection == Detection::BroadPhase;
        for s in 0..g.n_free {
            let Some(h) = self.handles[g.id[s] as usize] else {
                continue;
            };
            let at = Vector::new(g.x[s] as f32, g.y[s] as f32);
            if let Some(body) = h.body.and_then(|b| self.bodies.get_mut(b)) {
                body.set_translation(at, false);
            }
            if direct {
                // Without the pipeline nothing propagates body poses to colliders (and nothing could clear
                // their change flags): move the collider and hand its new AABB to the broad phase ourselves.
                // Colliders still without a leaf get it from `update` (they are in the modified list).
                if let Some(c) = self.colliders.get_mut(h.collider) {
                    c.set_translation(at);
                    if h.placed {
                        let aabb = c.compute_broad_phase_aabb(params, &self.bodies);
                        self.broad_phase.set_aabb(params, h.collider, aabb);
                    }
                }
            }
        }
    }

    /// Moves the bodies to the positions of `g`, runs Rapier's detection with `prediction` as the prediction
    /// distance and writes the candidate pairs as grain ids (each pair once, any order) into `out`.
    pub(super) fn detect(
        &mut self,
        g: &Grains,
        prediction: f32,
        out: &mut Vec<(GrainId, GrainId)>,
    ) {
        let params = IntegrationParameters {
            normalized_prediction_distance: prediction,
            dt: 0.0,
            ..Default::default()
        };
        self.sync(g, &params);
        out.clear();
        match self.detection {
            Detection::BroadPhase => self.broad_phase_only(&params),
            Detection::Pipeline => {
                // The pipeline takes insertions and removals from the sets itself.
                self.inserted.clear();
                self.removed.clear();
                self.pipeline.step(
                    prediction,
                    &mut self.islands,
                    &mut self.broad_phase,
                    &mut self.narrow_phase,
                    &mut self.bodies,
                    &mut self.colliders,
                    &(),
                    &(),
                );
            }
        }
        let grain = |c: ColliderHandle| self.colliders.get(c).map(|c| c.user_data as GrainId);
        match self.detection {
            Detection::BroadPhase => {
                out.extend(
                    self.pairs
                        .iter()
                        .filter_map(|&(a, b)| Some((grain(a)?, grain(b)?))),
                );
            }
            Detection::Pipeline => {
                out.extend(
                    self.narrow_phase
                        .contact_pairs()
                        .filter_map(|p| Some((grain(p.collider1)?, grain(p.collider2)?))),
                );
            }
        }
    }

    /// [`Detection::BroadPhase`]: one `BroadPhaseBvh::update` (moved leaves already refreshed by `sync`,
    /// new colliders passed as modified, removed ones as removed), then the pair set follows the events.
    fn broad_phase_only(&mut self, params: &IntegrationParameters) {
        // The set's own modified list would be the first touch of each collider only (its flags are never
        // cleared without the pipeline): drop it and pass exactly the colliders without a leaf yet.
        let _ = self.colliders.take_modified();
        self.modified.clear();
        for &id in &self.inserted {
            if let Some(h) = self.handles[id as usize].as_mut() {
                h.placed = true;
                self.modified.push(h.collider);
            }
        }
        self.inserted.clear();
        let removed = self.colliders.take_removed();
        self.events.clear();
        self.broad_phase.update(
            params,
            &self.colliders,
            &self.bodies,
            &self.modified,
            &removed,
            &mut self.events,
        );
        // Pairs of removed colliders vanish from the broad phase without an event.
        if !self.removed.is_empty() {
            let gone: HashSet<ColliderHandle> = self.removed.drain(..).collect();
            self.pairs
                .retain(|(a, b)| !gone.contains(a) && !gone.contains(b));
        }
        for e in self.events.drain(..) {
            match e {
                BroadPhasePairEvent::AddPair(p) => {
                    self.pairs.insert(ordered(p.collider1, p.collider2));
                }
                BroadPhasePairEvent::DeletePair(p) => {
                    self.pairs.remove(&ordered(p.collider1, p.collider2));
                }
            }
        }
    }
}
