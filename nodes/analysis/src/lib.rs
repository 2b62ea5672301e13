//! furuta-analysis
