//! Transforms: 16 numbers (a row-major 4×4 matrix) or a list of steps
//! `{"scale": [sx,sy,sz] | s}`, `{"rotate": {"axis": [x,y,z], "angle": deg}}`,
//! `{"translate": [x,y,z]}` applied in order.

use super::SceneError;
use glam::{DMat4, DVec3};
use serde_json::Value;

fn number(v: &Value, path: &str) -> Result<f64, SceneError> {
    match v.as_f64() {
        Some(x) if x.is_finite() => Ok(x),
        _ => Err(SceneError::invalid(path, "expected a finite number")),
    }
}

fn vec3(v: &Value, path: &str) -> Result<DVec3, SceneError> {
    match v.as_array() {
        Some(a) if a.len() == 3 => Ok(DVec3::new(
            number(&a[0], &format!("{path}/0"))?,
            number(&a[1], &format!("{path}/1"))?,
            number(&a[2], &format!("{path}/2"))?,
        )),
        _ => Err(SceneError::invalid(path, "expected [x, y, z]")),
    }
}

/// Parses and checks a transform; `path` is its JSON pointer.
pub fn parse_transform(v: &Value, path: &str) -> Result<DMat4, SceneError> {
    let Some(items) = v.as_array() else {
        return Err(SceneError::invalid(
            path,
            "a transform is 16 numbers (row-major 4×4) or a list of steps",
        ));
    };
    let m = if items.iter().all(|x| x.is_number()) && !items.is_empty() {
        if items.len() != 16 {
            return Err(SceneError::invalid(
                path,
                format!("a matrix needs 16 numbers, got {}", items.len()),
            ));
        }
        let mut rows = [0.0f64; 16];
        for (i, x) in items.iter().enumerate() {
            rows[i] = number(x, &format!("{path}/{i}"))?;
        }
        if rows[12] != 0.0 || rows[13] != 0.0 || rows[14] != 0.0 || rows[15] != 1.0 {
            return Err(SceneError::invalid(
                path,
                "the last row of the matrix must be [0, 0, 0, 1] (affine transforms only)",
            ));
        }
        // Row-major in the file; glam is column-major.
        DMat4::from_cols_array(&rows).transpose()
    } else {
        let mut m = DMat4::IDENTITY;
        for (i, step) in items.iter().enumerate() {
            let sp = format!("{path}/{i}");
            let Some(obj) = step.as_object().filter(|o| o.len() == 1) else {
                return Err(SceneError::invalid(
                    sp,
                    "a step is one of {\"scale\": …}, {\"rotate\": …}, {\"translate\": …}",
                ));
            };
            let (key, val) = obj.iter().next().unwrap();
            let kp = format!("{sp}/{key}");
            let s = match key.as_str() {
                "scale" => {
                    let s = if val.is_number() {
                        DVec3::splat(number(val, &kp)?)
                    } else {
                        vec3(val, &kp)?
                    };
                    DMat4::from_scale(s)
                }
                "translate" => DMat4::from_translation(vec3(val, &kp)?),
                "rotate" => {
                    let Some(r) = val.as_object() else {
                        return Err(SceneError::invalid(
                            kp,
                            "rotate takes {\"axis\": [x, y, z], \"angle\": degrees}",
                        ));
                    };
                    if let Some(k) = r.keys().find(|k| *k != "axis" && *k != "angle") {
                        return Err(SceneError::invalid(
                            format!("{kp}/{k}"),
                            format!("unknown field `{k}`, expected `axis` or `angle`"),
                        ));
                    }
                    let axis = vec3(r.get("axis").unwrap_or(&Value::Null), &format!("{kp}/axis"))?;
                    let angle = number(
                        r.get("angle").unwrap_or(&Value::Null),
                        &format!("{kp}/angle"),
                    )?;
                    if axis.length() == 0.0 {
                        return Err(SceneError::invalid(
                            format!("{kp}/axis"),
                            "the rotation axis must not be zero",
                        ));
                    }
                    DMat4::from_axis_angle(axis.normalize(), angle.to_radians())
                }
                other => {
                    return Err(SceneError::invalid(
                        kp,
                        format!(
                            "unknown transform step `{other}`, expected scale, rotate or translate"
                        ),
                    ));
                }
            };
            m = s * m;
        }
        m
    };
    let det = m.determinant();
    let scale =
        m.x_axis.truncate().length() * m.y_axis.truncate().length() * m.z_axis.truncate().length();
    if !det.is_finite() || det == 0.0 || det.abs() <= 1e-12 * scale {
        return Err(SceneError::invalid(
            path,
            "the transform is singular (it flattens space)",
        ));
    }
    Ok(m)
}
