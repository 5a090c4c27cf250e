//! Task scenarios: the world the simulator, the camera and the demonstration generator share.
//!
//! One definition per scenario, so the rendered images, the generated demonstrations and the
//! physics all agree on where things are.

pub mod cubesat;
pub mod pick_place;
