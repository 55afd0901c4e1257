//! Gymnasium-v5-exact MuJoCo environments.
