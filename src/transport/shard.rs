//! Which converters one monitor serves (`--converters PATTERN`), and which
//! of the monitors serving the same converters publishes (hot standby).
//!
//! A farm is split by converter id: each monitor is given one pattern, a
//! single key chunk where `*` stands for any run of characters (`wt-0*`,
//! `farm-a-*`, `*`). Over Zenoh it becomes the chunk of every key the
//! monitor subscribes to, answers or watches (`*` alone stays Zenoh's chunk
//! wildcard, `*` inside a chunk is Zenoh's `$*`), so two monitors with
//! disjoint patterns never subscribe to, publish for or answer queries about
//! the same converter. DDS carries every converter on one topic: there the
//! same pattern filters what is taken (`Shard::matches`).
//!
//! Monitors given the same pattern form one shard: each declares a
//! liveliness token `tlroa/monitors/<shard>/<rank>`, and the one with the
//! lowest rank (start time, then id) publishes; the others follow the same
//! stream with their tables ready and take over when its token vanishes.
//! The order is the same on every monitor (it is read off the same set of
//! tokens), and a monitor that starts later never preempts the one
//! publishing.

use std::collections::BTreeSet;

use super::TransportError;

/// A converter pattern: one key chunk, `*` = any run of characters.
#[derive(Debug, Clone, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct Shard {
    pattern: String,
}

impl Default for Shard {
    /// Every converter.
    fn default() -> Self {
        Shard {
            pattern: "*".into(),
        }
    }
}

impl Shard {
    /// A pattern such as `wt-0*`; refused if it is empty or holds `/` or one
    /// of Zenoh's reserved characters (`$ ? #`), or starts with `@`.
    pub fn parse(pattern: &str) -> Result<Shard, TransportError> {
        let bad = pattern.is_empty()
            || pattern.contains(['/', '$', '?', '#'])
            || pattern.starts_with('@')
            || pattern.chars().any(char::is_whitespace);
        if bad {
            return Err(TransportError::Config(format!(
                "converter pattern {pattern:?}: one key chunk, `*` for any run of characters \
                 (no `/`, `$`, `?`, `#`, spaces or leading `@`), e.g. wt-0*"
            )));
        }
        // `**` would be Zenoh's multi-chunk wildcard: within one chunk it
        // means the same as `*`.
        let mut collapsed = String::with_capacity(pattern.len());
        for c in pattern.chars() {
            if !(c == '*' && collapsed.ends_with('*')) {
                collapsed.push(c);
            }
        }
        Ok(Shard { pattern: collapsed })
    }

    /// The pattern as given (stars collapsed).
    pub fn pattern(&self) -> &str {
        &self.pattern
    }

    /// Whether this shard serves every converter.
    pub fn is_all(&self) -> bool {
        self.pattern == "*"
    }

    /// Whether `converter_id` is served by this shard.
    pub fn matches(&self, converter_id: &str) -> bool {
        self.is_all() || glob(self.pattern.as_bytes(), converter_id.as_bytes())
    }

    /// The pattern as one Zenoh key chunk (`*` alone, else `$*` for each star).
    pub fn key_chunk(&self) -> String {
        if self.is_all() {
            "*".into()
        } else {
            self.pattern.replace('*', "$*")
        }
    }

    /// The shard's name in the monitors' liveliness tokens: the pattern with
    /// each `*` written `+` (a token is a concrete key, no wildcard in it).
    pub fn name(&self) -> String {
        self.pattern.replace('*', "+")
    }
}

impl TryFrom<String> for Shard {
    type Error = TransportError;
    fn try_from(s: String) -> Result<Shard, TransportError> {
        Shard::parse(&s)
    }
}

impl From<Shard> for String {
    fn from(s: Shard) -> String {
        s.pattern
    }
}

impl std::str::FromStr for Shard {
    type Err = TransportError;
    fn from_str(s: &str) -> Result<Shard, TransportError> {
        Shard::parse(s)
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.pattern)
    }
}

/// `*` matches any run of bytes (ids are matched byte by byte: a star
/// never splits a UTF-8 character in a way that matters, since the literal
/// parts are whole characters).
fn glob(pattern: &[u8], text: &[u8]) -> bool {
    let (mut p, mut t) = (0, 0);
    let mut back: Option<(usize, usize)> = None;
    while t < text.len() {
        if p < pattern.len() && pattern[p] == b'*' {
            back = Some((p, t));
            p += 1;
        } else if p < pattern.len() && pattern[p] == text[t] {
            p += 1;
            t += 1;
        } else if let Some((bp, bt)) = back {
            p = bp + 1;
            t = bt + 1;
            back = Some((bp, bt + 1));
        } else {
            return false;
        }
    }
    pattern[p..].iter().all(|&c| c == b'*')
}

/// One monitor's place in its shard's order: start time first (the one
/// that has been up longest publishes), then its id.
pub fn rank(start_unix_ms: u64, monitor_id: &str) -> String {
    // 13 digits: milliseconds until the year 2286, so that the strings sort
    // as the numbers do.
    format!("{start_unix_ms:013}-{monitor_id}")
}

/// Whether the monitor of rank `me` publishes, given the ranks of the other
/// live monitors of its shard.
pub fn is_active(me: &str, others: &BTreeSet<String>) -> bool {
    others.iter().all(|o| o.as_str() >= me)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn patterns_match_as_globs() {
        let s = Shard::parse("wt-0*").unwrap();
        assert!(s.matches("wt-0") && s.matches("wt-07") && s.matches("wt-0x-1"));
        assert!(!s.matches("wt-10") && !s.matches("xwt-01") && !s.matches("wt-"));
        let mid = Shard::parse("a*b*c").unwrap();
        assert!(mid.matches("abc") && mid.matches("a-b-c") && mid.matches("aXbYbZc"));
        assert!(!mid.matches("acb") && !mid.matches("abcd"));
        let exact = Shard::parse("wt-01").unwrap();
        assert!(exact.matches("wt-01") && !exact.matches("wt-011"));
        assert!(Shard::default().matches("anything") && Shard::default().is_all());
    }

    #[test]
    fn patterns_become_zenoh_chunks_and_token_names() {
        assert_eq!(Shard::parse("*").unwrap().key_chunk(), "*");
        assert_eq!(Shard::parse("**").unwrap().key_chunk(), "*");
        assert_eq!(Shard::parse("wt-0*").unwrap().key_chunk(), "wt-0$*");
        assert_eq!(Shard::parse("a**b").unwrap().key_chunk(), "a$*b");
        assert_eq!(Shard::parse("wt-0*").unwrap().name(), "wt-0+");
    }

    #[test]
    fn bad_patterns_are_refused() {
        for p in ["", "a/b", "wt-$*", "a?b", "a#", "@x", "w t"] {
            let e = Shard::parse(p).unwrap_err().to_string();
            assert!(e.contains("converter pattern"), "{p}: {e}");
        }
    }

    #[test]
    fn the_oldest_monitor_publishes_and_the_next_takes_over() {
        let a = rank(1_000, "mon-a");
        let b = rank(2_000, "mon-b");
        let c = rank(2_000, "mon-c");
        assert!(a < b && b < c);
        let mut live: BTreeSet<String> = [b.clone(), c.clone()].into();
        assert!(is_active(&a, &live));
        live.insert(a.clone());
        live.remove(&b);
        assert!(!is_active(&b, &live), "b follows while a is up");
        live.remove(&a);
        assert!(is_active(&b, &live), "b takes over when a's token vanishes");
        assert!(!is_active(&c, &[b].into()));
        assert!(is_active(&a, &BTreeSet::new()), "alone: publishes");
    }
}
