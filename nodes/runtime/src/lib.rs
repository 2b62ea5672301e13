//! furuta-runtime
