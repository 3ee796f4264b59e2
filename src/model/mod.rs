//! The mechanics of a contact network: rattlers and statistics, the contact law and its kinematics, the
//! Mandel notation of the stiffness, fluctuation fields and what is measured on them, the invariance transforms of an assembly, and
//! synthetic packings (lattices, FIRE-relaxed soft spheres).

pub mod contact;
pub mod field;
pub mod fluctuation;
pub mod mandel;
pub mod network;
pub mod synth;
pub mod transform;
