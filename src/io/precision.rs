//! The precision a text file was written with, and the largest gap it can hide between touching spheres.
//!
//! A LAMMPS/LIGGGHTS `dump custom` writes `%g`: 6 significant digits. A value written with `d` significant
//! digits whose leading digit has decimal exponent `E` carries a rounding error of at most
//! `½·10^(E − d + 1)` (half a unit in its last place). Two touching spheres written that way can show an
//! apparent gap `|l| − (R_p + R_q)` as large as the rounding of the branch vector projected on the normal
//! plus the rounding of both radii; `gap_bound` is that bound.
//!
//! `d` is the *largest* number of significant digits found among the values: `%g` strips trailing zeros
//! (1.5 is written `1.5`, meaning 1.50000), so fewer digits in one value say nothing, while one value with
//! 6 digits and none with more says the writer kept 6. Files written with 15 digits or more are full
//! precision (shortest round-trip or `%.17g`); files whose values all have at most 2 digits are exact
//! lattice sites (`0.0`, `2.0`), not data rounded to 2 digits — nobody writes a packing that way.

use nalgebra::Vector3;

/// Fewest significant digits that count as full double precision: shortest round-trip output of a generic
/// double has 15–17 digits; `%.15g` is already below the 1e-9 relative floor of the reader.
pub const FULL_PRECISION_DIGITS: u32 = 15;

/// At most this many digits everywhere: exact small numbers (lattices), not a rounded file.
const EXACT_DIGITS: u32 = 2;

/// A decimal number as written: its significant digits and the decimal exponent of its leading digit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Written {
    /// Significant digits, from the first nonzero digit to the last digit written (trailing zeros of the
    /// mantissa count: `1.50` has 3). Zero for the number zero.
    pub digits: u32,
    /// Decimal exponent of the leading nonzero digit (`123.4` → 2, `0.05` → −2).
    pub exponent: i32,
}

/// Reads the digits of a decimal number (`-1.2345e-03`, `17.5`, `1e5`); `None` if it is not one
/// (`inf`, `nan`, hexadecimal, empty).
pub fn written(text: &str) -> Option<Written> {
    let t = text.trim();
    let t = t.strip_prefix(['-', '+']).unwrap_or(t);
    let (mantissa, exp) = match t.find(['e', 'E']) {
        Some(i) => (&t[..i], t[i + 1..].parse::<i32>().ok()?),
        None => (t, 0),
    };
    let (int, frac) = match mantissa.split_once('.') {
        Some((a, b)) => (a, b),
        None => (mantissa, ""),
    };
    if (int.is_empty() && frac.is_empty())
        || !int.bytes().all(|b| b.is_ascii_digit())
        || !frac.bytes().all(|b| b.is_ascii_digit())
    {
        return None;
    }
    let all: Vec<u8> = int.bytes().chain(frac.bytes()).collect();
    let Some(first) = all.iter().position(|&b| b != b'0') else {
        return Some(Written {
            digits: 0,
            exponent: 0,
        });
    };
    // The leading digit sits at position `first` of int ++ frac; int.len() − 1 − first is its exponent.
    let exponent = int.len() as i32 - 1 - first as i32 + exp;
    Some(Written {
        digits: (all.len() - first) as u32,
        exponent,
    })
}

/// The precision of a whole file: the largest digit count over its values.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DigitCount {
    /// Largest number of significant digits seen so far.
    pub max_digits: u32,
}

impl DigitCount {
    /// Takes one value into account.
    pub fn add(&mut self, w: Written) {
        self.max_digits = self.max_digits.max(w.digits);
    }

    /// `Some(d)` when the file was written with `d` < 15 significant digits (`d` ≥ 3); `None` for full
    /// precision or exact lattice numbers (see the module comment).
    pub fn limited(&self) -> Option<u32> {
        (self.max_digits > EXACT_DIGITS && self.max_digits < FULL_PRECISION_DIGITS)
            .then_some(self.max_digits)
    }
}

/// Half a unit in the last place of a value written with `d` significant digits: `½·10^(E − d + 1)`;
/// zero for the number zero (`%g` writes tiny numbers in exponent form, never as `0`).
pub fn rounding(w: Written, d: u32) -> f64 {
    if w.digits == 0 {
        return 0.0;
    }
    0.5 * 10f64.powi(w.exponent - d as i32 + 1)
}

/// Largest apparent gap between two touching spheres whose coordinates and radii carry the rounding
/// errors `ep`, `eq` (per coordinate) and `erp`, `erq`: to first order the gap changes by `n·δl − δR_p −
/// δR_q`, and `|n·δl| ≤ Σ_k |n_k| (ε_pk + ε_qk)`.
pub fn gap_bound(
    normal: &Vector3<f64>,
    ep: &Vector3<f64>,
    eq: &Vector3<f64>,
    erp: f64,
    erq: f64,
) -> f64 {
    (0..3)
        .map(|k| normal[k].abs() * (ep[k] + eq[k]))
        .sum::<f64>()
        + erp
        + erq
}

#[cfg(test)]
mod tests {
    use super::*;

    fn w(s: &str) -> Written {
        written(s).unwrap()
    }

    #[test]
    fn digits_and_exponents_as_written() {
        assert_eq!(
            w("12.3456"),
            Written {
                digits: 6,
                exponent: 1
            }
        );
        assert_eq!(
            w("-0.00123450"),
            Written {
                digits: 6,
                exponent: -3
            }
        );
        assert_eq!(
            w("1.23457e-05"),
            Written {
                digits: 6,
                exponent: -5
            }
        );
        assert_eq!(
            w("1e5"),
            Written {
                digits: 1,
                exponent: 5
            }
        );
        assert_eq!(
            w("17.581858228421613"),
            Written {
                digits: 17,
                exponent: 1
            }
        );
        assert_eq!(
            w("2.0"),
            Written {
                digits: 2,
                exponent: 0
            }
        );
        assert_eq!(w("0").digits, 0);
        assert_eq!(
            w(".5"),
            Written {
                digits: 1,
                exponent: -1
            }
        );
        for bad in ["", "inf", "NaN", "1.2.3", "0x1p3", "e5", "1e"] {
            assert!(written(bad).is_none(), "{bad}");
        }
    }

    #[test]
    fn rounding_is_half_a_unit_in_the_last_place() {
        // 12.3456 at 6 digits: last place 1e-4.
        assert_eq!(rounding(w("12.3456"), 6), 0.5e-4);
        // 1.5 in a %g file means 1.50000: last place 1e-5, though only 2 digits were written.
        assert!((rounding(w("1.5"), 6) - 0.5e-5).abs() < 1e-20);
        assert_eq!(rounding(w("0"), 6), 0.0);
    }

    #[test]
    fn file_precision_from_the_largest_digit_count() {
        let mut c = DigitCount::default();
        for s in ["1.5", "12.3456", "2"] {
            c.add(w(s));
        }
        assert_eq!(c.limited(), Some(6));
        c.add(w("17.581858228421613"));
        assert_eq!(c.limited(), None);
        let mut lattice = DigitCount::default();
        for s in ["0.0", "2.0", "1.0"] {
            lattice.add(w(s));
        }
        assert_eq!(lattice.limited(), None);
    }

    #[test]
    fn gap_bound_is_reached_by_the_worst_rounding() {
        // Two unit spheres touching along x at 12.3456 ± rounding: moving each centre by half a unit in
        // the last place, outward, and shrinking each radius likewise opens a gap of exactly the bound.
        let e = Vector3::new(0.5e-4, 0.5e-4, 0.5e-4);
        let b = gap_bound(&Vector3::x(), &e, &e, 0.5e-5, 0.5e-5);
        let (xp, xq) = (12.3456 - 0.5e-4, 14.3456 + 0.5e-4);
        let gap = (xq - xp) - 2.0 * (1.0 - 0.5e-5);
        assert!((gap - b).abs() < 1e-12, "{gap} vs {b}");
    }
}
