//! Rapier engine (placeholder, being written).
use super::*;
/// Rapier engine.
pub struct RapierEngine {}
impl RapierEngine {
    /// New engine.
    pub fn new(_setup: Setup) -> Self {
        unimplemented!("rapier engine")
    }
}
impl Engine for RapierEngine {
    fn kind(&self) -> EngineKind {
        EngineKind::Rapier
    }
    fn grains(&self) -> &Grains {
        unimplemented!()
    }
    fn dt(&self) -> f64 {
        unimplemented!()
    }
    fn time(&self) -> f64 {
        unimplemented!()
    }
    fn steps(&self) -> u64 {
        unimplemented!()
    }
    fn set_clock(&mut self, _time: f64, _steps: u64) {
        unimplemented!()
    }
    fn step(&mut self) {
        unimplemented!()
    }
    fn add_grains(&mut self, _specs: &[GrainSpec]) -> Vec<GrainId> {
        unimplemented!()
    }
    fn remove_grains(&mut self, _ids: &[GrainId]) {
        unimplemented!()
    }
    fn stats(&self) -> &ContactStats {
        unimplemented!()
    }
    fn contacts(&self) -> Vec<ContactRecord> {
        unimplemented!()
    }
    fn restore_contacts(&mut self, _records: &[ContactRecord]) {
        unimplemented!()
    }
    fn restore_grains(&mut self, _grains: Grains) {
        unimplemented!()
    }
    fn stage_times(&self) -> StageTimes {
        unimplemented!()
    }
    fn detections(&self) -> u64 {
        unimplemented!()
    }
}
