//! furuta-evaluator
