//! CILO: datasets, expert policies, networks and the training loop.

pub mod algo;
pub mod config;
pub mod data;
pub mod demo;
pub mod io;
pub mod lqr;
pub mod nn;
pub mod policy;
pub mod reproduce;
pub mod run;
