//! Spray deposition: the gun's flux model and the film it leaves on a part's mesh along an
//! executed path.

mod deposition;
mod gun;
mod gun_body;

pub use deposition::{
    ConeQuadrature, Deposition, PaintSurface, SpraySample, Visited, deposit, face_to_vertex,
};
pub use gun::{FluxProfile, SprayGun};
pub use gun_body::GunBody;
