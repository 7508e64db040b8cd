//! Primitive parameters written before the one vocabulary: `gram_min_rcond` (a smallest
//! reciprocal condition number) is read as `gram_max_cond = 1 / gram_min_rcond`, the convention
//! of every threshold that picks a factorisation. (The renamed noisy-fit keys need no help:
//! `primitive::PrimitiveParams` accepts their old names as serde aliases.)

use serde_json::Value;

/// The key that held the Gram route's threshold as a reciprocal condition number.
const OLD_GRAM_KEY: &str = "gram_min_rcond";

/// Rewrites, in every object of `v`, `gram_min_rcond = r` as `gram_max_cond = 1 / r` (`r = 0`,
/// which kept the Gram route whenever the Cholesky factorisation succeeded, as `f64::MAX`).
/// A value that is not a number is left for serde to reject under its old name.
pub fn upgrade_primitive_params(v: &mut Value) {
    match v {
        Value::Object(map) => {
            if let Some(r) = map.get(OLD_GRAM_KEY).and_then(Value::as_f64) {
                let cond = if r > 0.0 { 1.0 / r } else { f64::MAX };
                if let Some(cond) = serde_json::Number::from_f64(cond) {
                    map.remove(OLD_GRAM_KEY);
                    map.insert("gram_max_cond".into(), Value::Number(cond));
                }
            }
            map.values_mut().for_each(upgrade_primitive_params);
        }
        Value::Array(items) => items.iter_mut().for_each(upgrade_primitive_params),
        _ => {}
    }
}

/// `primitive::PrimitiveParams` from JSON text (`kdmp fit --params FILE.json`), old keys
/// upgraded ([`upgrade_primitive_params`]).
///
/// # Errors
/// The JSON or field error, as `serde_json` reports it.
pub fn primitive_params_from_json(text: &str) -> serde_json::Result<primitive::PrimitiveParams> {
    let mut v: Value = serde_json::from_str(text)?;
    upgrade_primitive_params(&mut v);
    serde_json::from_value(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn old_parameter_files_read_in_the_one_vocabulary() {
        // Keys as a file of the previous release wrote them.
        let old = r#"{"gram_min_rcond": 0.001, "noise_sigma": 0.015, "noisy_copies": 4,
                      "noise_seed": 3, "noise_stream": 9, "noisy_column_budget": 50,
                      "noise_targets": "input"}"#;
        let p = primitive_params_from_json(old).expect("old keys read");
        assert!((p.gram_max_cond - 1000.0).abs() < 1e-9);
        assert_eq!(p.noisy_fit_sigma, 0.015);
        assert_eq!(p.noisy_fit_copies, 4);
        assert_eq!((p.noisy_fit_seed, p.noisy_fit_stream), (3, 9));
        assert_eq!(p.noisy_fit_column_budget, Some(50));
        assert_eq!(p.noisy_fit_targets, primitive::NoiseTargets::Input);
        let zero = primitive_params_from_json(r#"{"gram_min_rcond": 0}"#).unwrap();
        assert_eq!(zero.gram_max_cond, f64::MAX);
        // The new spelling is unchanged, and an unknown key is still an error.
        let new = primitive_params_from_json(r#"{"gram_max_cond": 50.0}"#).unwrap();
        assert_eq!(new.gram_max_cond, 50.0);
        assert!(primitive_params_from_json(r#"{"gram_min_rcondd": 1}"#).is_err());
    }
}
