//! The tasks: what is specific to each closed loop (scenario, world set-up, controller,
//! recorder, report). Tasks may build on each other (the full task starts with the
//! pre-alignment loop); nothing in [`crate::runtime`] imports a task.

pub mod full_task;
pub mod peg_in_hole;
pub mod pre_align;
