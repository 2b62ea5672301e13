//! Which topics to record or play, as `ros2 bag record` selects them: names, a regex, and the
//! exclusions (names or a regex) that win over both.

use regex_lite::Regex;

use crate::error::{BagError, Result};

/// Include/exclude rules for topic names. With no include rule every topic is included.
#[derive(Debug, Clone, Default)]
pub struct TopicFilter {
    include: Vec<String>,
    include_regex: Option<Regex>,
    exclude: Vec<String>,
    exclude_regex: Option<Regex>,
}

/// The regex crate's multi-line diagnostic as one line.
fn one_line(text: &str) -> String {
    text.lines().map(str::trim).filter(|l| !l.is_empty() && !l.chars().all(|c| c == '^')).collect::<Vec<_>>().join(" ")
}

fn compile(pattern: Option<&str>) -> Result<Option<Regex>> {
    pattern
        .filter(|p| !p.is_empty())
        .map(|p| Regex::new(p).map_err(|e| BagError::BadPattern { pattern: p.to_string(), reason: one_line(&e.to_string()) }))
        .transpose()
}

impl TopicFilter {
    /// Every topic.
    pub fn all() -> Self {
        Self::default()
    }

    /// `include` names and/or `include_regex` (found anywhere in the name, as `ros2 bag record -e`);
    /// `exclude` names and `exclude_regex` remove topics from that.
    pub fn new(include: &[String], include_regex: Option<&str>, exclude: &[String], exclude_regex: Option<&str>) -> Result<Self> {
        Ok(Self {
            include: include.to_vec(),
            include_regex: compile(include_regex)?,
            exclude: exclude.to_vec(),
            exclude_regex: compile(exclude_regex)?,
        })
    }

    /// Excludes these names too.
    pub fn exclude_also(&mut self, topics: &[&str]) {
        self.exclude.extend(topics.iter().map(|t| t.to_string()));
    }

    pub fn accepts(&self, topic: &str) -> bool {
        if self.exclude.iter().any(|t| t == topic) || self.exclude_regex.as_ref().is_some_and(|r| r.is_match(topic)) {
            return false;
        }
        if self.include.is_empty() && self.include_regex.is_none() {
            return true;
        }
        self.include.iter().any(|t| t == topic) || self.include_regex.as_ref().is_some_and(|r| r.is_match(topic))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_regex_and_exclusions() {
        let all = TopicFilter::all();
        assert!(all.accepts("/qube/state") && all.accepts("/clock"));
        let f = TopicFilter::new(&["/clock".into()], Some("^/qube/"), &["/qube/joint_states".into()], None).unwrap();
        assert!(f.accepts("/clock") && f.accepts("/qube/state") && f.accepts("/qube/command"));
        assert!(!f.accepts("/qube/joint_states"), "an exclusion wins over the include regex");
        assert!(!f.accepts("/episode/result"), "neither named nor matched");
        let f = TopicFilter::new(&[], None, &[], Some("joint|clock")).unwrap();
        assert!(!f.accepts("/clock") && !f.accepts("/qube/joint_states") && f.accepts("/qube/state"));
        let e = TopicFilter::new(&[], Some("(unclosed"), &[], None).unwrap_err();
        assert!(e.to_string().contains("(unclosed"), "{e}");
    }
}
