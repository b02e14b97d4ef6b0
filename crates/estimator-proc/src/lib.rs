//! The environment-impedance estimator (8)-(14) (projection gradient, or RLS with forgetting in the
//! same box) and the duality-principle impedance selector (21)-(22).
//!
//! Pure: [`EnvironmentEstimator::update`] integrates one plant sample; [`ImpedanceSelector::select`]
//! maps the estimate to the desired robot impedance.

pub mod estimator;
pub mod selector;

pub use estimator::EnvironmentEstimator;
pub use selector::ImpedanceSelector;
