//! Policies: SB3 zoo experts, linear controllers, random.
