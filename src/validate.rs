//! Argument checks shared by the crate: finite, positive, every element finite, sizes that fit.

use crate::error::{Error, Result};

/// Check that `value` is finite; `arg` names it in the error.
pub fn finite(arg: &str, value: f64) -> Result<f64> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(Error::value(arg, format!("must be finite, got {value}")))
    }
}

/// Check that `value` is finite and strictly positive.
pub fn positive(arg: &str, value: f64) -> Result<f64> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(Error::value(
            arg,
            format!("must be a finite number > 0, got {value}"),
        ))
    }
}

/// Check that every element of `values` is finite.
pub fn all_finite(arg: &str, values: &[f64]) -> Result<()> {
    // Branch-free pass first (x · 0 is 0 for finite x and NaN otherwise), the search only on failure.
    let clean = values
        .chunks(256)
        .all(|c| c.iter().fold(0.0, |a, v| a + v * 0.0) == 0.0);
    if clean {
        return Ok(());
    }
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(Error::value(
            arg,
            format!("must be finite; element {i} is {}", values[i]),
        )),
    }
}

/// Multiply sizes with overflow checks; `what` names the array in the error.
pub fn checked_len(what: &str, dims: &[usize]) -> Result<usize> {
    let mut n: usize = 1;
    let mut wide: u128 = 1;
    let mut overflow = false;
    for &d in dims {
        wide = wide.saturating_mul(d as u128);
        match n.checked_mul(d) {
            Some(v) => n = v,
            None => overflow = true,
        }
    }
    let bytes = wide.saturating_mul(8);
    if overflow || bytes > isize::MAX as u128 {
        return Err(Error::Memory {
            what: what.into(),
            bytes: Some(bytes),
        });
    }
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checks() {
        assert!(positive("mass", 0.0).is_err());
        assert!(positive("mass", f64::NAN).is_err());
        assert_eq!(positive("mass", 1.5), Ok(1.5));
        assert!(finite("x", f64::INFINITY).is_err());
        assert!(all_finite("u", &[1.0, f64::NAN])
            .unwrap_err()
            .to_string()
            .contains("element 1"));
        assert!(matches!(
            checked_len("x", &[usize::MAX, 2]),
            Err(Error::Memory { .. })
        ));
        assert_eq!(checked_len("x", &[3, 4]), Ok(12));
    }
}
