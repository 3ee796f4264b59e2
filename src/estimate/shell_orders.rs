//! The shell orders of a LAF run, one grammar for the command line (`1..4`, `2,3`, `3`, `none`) and one
//! rule for every source (the scene file's arrays too): orders from 1 to [`MAX_SHELL_ORDER`].

use std::str::FromStr;

/// The largest shell order accepted: a shell of order 12 already wraps the 2,000-particle cells.
pub const MAX_SHELL_ORDER: usize = 12;

/// Why shell orders were refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ShellOrdersError {
    #[error("`{0}`: expected `1..4`, `2,3`, `3` or `none`")]
    Syntax(String),
    #[error("shell order {0}: must be 1..={MAX_SHELL_ORDER}")]
    OutOfRange(usize),
    #[error("`{0}`: the range is empty")]
    EmptyRange(String),
}

/// Shell orders, each in `1..=MAX_SHELL_ORDER` (possibly none).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ShellOrders(Vec<usize>);

impl ShellOrders {
    /// Checks every order against the one rule.
    pub fn new(orders: Vec<usize>) -> Result<Self, ShellOrdersError> {
        match orders.iter().find(|&&m| m == 0 || m > MAX_SHELL_ORDER) {
            Some(&m) => Err(ShellOrdersError::OutOfRange(m)),
            None => Ok(Self(orders)),
        }
    }

    /// The orders, in the order given.
    pub fn orders(&self) -> &[usize] {
        &self.0
    }

    /// The orders as a vector.
    pub fn into_vec(self) -> Vec<usize> {
        self.0
    }
}

impl FromStr for ShellOrders {
    type Err = ShellOrdersError;

    /// `a..b` (inclusive; `a..=b` too), `a,b,…`, `a`, or `none` / empty.
    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let text = text.trim();
        if text == "none" || text.is_empty() {
            return Ok(Self::default());
        }
        let syntax = || ShellOrdersError::Syntax(text.to_string());
        let number = |s: &str| s.trim().parse::<usize>().map_err(|_| syntax());
        if let Some((a, b)) = text.split_once("..") {
            let (a, b) = (number(a)?, number(b.trim().trim_start_matches('='))?);
            if b < a {
                return Err(ShellOrdersError::EmptyRange(text.to_string()));
            }
            return Self::new((a..=b).collect());
        }
        Self::new(text.split(',').map(number).collect::<Result<_, _>>()?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grammar_and_rule() {
        let p = |s: &str| s.parse::<ShellOrders>().map(ShellOrders::into_vec);
        assert_eq!(p("1..4"), Ok(vec![1, 2, 3, 4]));
        assert_eq!(p("2..=3"), Ok(vec![2, 3]));
        assert_eq!(p(" 2, 3 "), Ok(vec![2, 3]));
        assert_eq!(p("3"), Ok(vec![3]));
        assert_eq!(p("none"), Ok(vec![]));
        assert_eq!(p("0..2"), Err(ShellOrdersError::OutOfRange(0)));
        assert_eq!(p("13"), Err(ShellOrdersError::OutOfRange(13)));
        assert!(matches!(p("4..2"), Err(ShellOrdersError::EmptyRange(_))));
        assert!(matches!(p("a..b"), Err(ShellOrdersError::Syntax(_))));
        assert!(matches!(p("1;2"), Err(ShellOrdersError::Syntax(_))));
        assert_eq!(ShellOrders::new(vec![12]).unwrap().orders(), [12]);
    }
}
