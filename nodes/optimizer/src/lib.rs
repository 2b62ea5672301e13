//! furuta-optimizer
