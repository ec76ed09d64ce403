//! # granpile-hooks: granular contact laws
//!
//! The contact laws of granpile (MODEL §3) as small composable sub-models with no dependency on any physics
//! engine. Where each formula lives:
//! - [`geometry`]: overlap δ, normal n, tangent t, lever arms a = R − δ/2, the overlap chord;
//! - [`normal`]: linear spring-dashpot f_n = max(0, k_n δ − γ_n v_n), Schwager–Pöschel restitution and
//!   contact duration, ζ from e_n (§3.1);
//! - [`tangential`]: Cundall–Strack spring with Coulomb cap (§3.2), configuration;
//! - [`rolling`]: Jiang rolling resistance, fixed or contact-length dependent l_c (§3.3), configuration, and
//!   the two options `displacement` (spin or rolling velocity) and `substrate`;
//! - [`slider`]: the capped spring-dashpot kernel shared by the tangential and rolling laws;
//! - [`law`]: composition, per-contact history layout, and [`law::ContactLaws::evaluate`], the one kernel
//!   both engines call;
//! - [`kernel`]: that kernel with the sub-models a scene uses fixed at set-up
//!   ([`law::ContactLaws::with_kernel`]), so that a force loop is compiled once per law combination;
//! - [`history`]: how each history value transforms when a pair's i and j swap;
//! - [`stability`]: stability bound of every active mode and the default time step (§4).

pub mod error;
pub mod geometry;
pub mod history;
pub mod kernel;
pub mod law;
pub mod normal;
pub mod real;
pub mod rolling;
pub mod slider;
pub mod stability;
pub mod tangential;

pub use error::LawError;
pub use geometry::ContactGeometry;
pub use law::{
    Advance, ContactLaws, ContactResponse, HistoryLayout, Kinematics, LawConfig, RelativeMotion,
};
pub use real::Real;
pub use stability::{GrainExtremes, ModeBound};
