//! Report tables: the generation table of METRICS.md as markdown (units in the header) and the
//! tracking summary table. Rows are JSON objects keyed by metric field names, so a row may carry
//! only some metrics (the GT row has no "difference from GT" columns): missing cells print "–";
//! a `<key>_std` entry prints as "mean ± std".

use super::metrics::TrackingSummary;
use serde_json::Value;

/// One table column: the metric's field name, its header (with unit) and its column group.
#[derive(Clone, Copy, Debug)]
pub struct Column {
    pub key: &'static str,
    pub header: &'static str,
    pub group: &'static str,
}

const fn col(key: &'static str, header: &'static str, group: &'static str) -> Column {
    Column { key, header, group }
}

/// Columns of the generation table, in CHOIS's order.
pub const GENERATION_COLUMNS: [Column; 14] = [
    col("t_s_mm", "T_s (mm)", "condition matching"),
    col("t_e_mm", "T_e (mm)", "condition matching"),
    col("t_xy_mm", "T_xy (mm)", "condition matching"),
    col("h_feet_mm", "H_feet (mm)", "human motion"),
    col("fs_mm", "FS (mm/frame)", "human motion"),
    col("c_prec", "C_prec", "interaction"),
    col("c_rec", "C_rec", "interaction"),
    col("c_f1", "C_F1", "interaction"),
    col("c_percent", "C_% (fraction)", "interaction"),
    col("p_hand_mm", "P_hand (mm)", "interaction"),
    col("mpjpe_mm", "MPJPE (mm)", "difference from GT"),
    col("t_root_mm", "T_root (mm)", "difference from GT"),
    col("t_obj_mm", "T_obj (mm)", "difference from GT"),
    col("o_obj", "O_obj (unitless)", "difference from GT"),
];

/// Markdown table of `columns` with one row per (label, metrics as a JSON object).
pub fn markdown_table(columns: &[Column], rows: &[(String, Value)]) -> String {
    let mut s = String::new();
    s.push_str("| |");
    for c in columns {
        s.push_str(&format!(" {} |", c.header));
    }
    s.push_str("\n|---|");
    s.push_str(&"---|".repeat(columns.len()));
    s.push('\n');
    for (label, values) in rows {
        s.push_str(&format!("| {label} |"));
        for c in columns {
            let std = values.get(format!("{}_std", c.key)).and_then(Value::as_f64);
            let cell = match (values.get(c.key).and_then(Value::as_f64), std) {
                (Some(v), Some(sd)) => format!("{} ± {}", format_value(v), format_value(sd)),
                (Some(v), None) => format_value(v),
                _ => "–".to_string(),
            };
            s.push_str(&format!(" {cell} |"));
        }
        s.push('\n');
    }
    s
}

/// The generation table (METRICS.md columns, units in the header).
pub fn generation_table(rows: &[(String, Value)]) -> String {
    markdown_table(&GENERATION_COLUMNS, rows)
}

/// Keys of the physical-consistency columns (a subset of the generation table).
pub const PHYSICAL_KEYS: [&str; 4] = ["h_feet_mm", "fs_mm", "c_percent", "p_hand_mm"];

/// The physical-consistency table (H_feet, FS, C_%, P_hand) for rows such as "after tracking".
pub fn physical_table(rows: &[(String, Value)]) -> String {
    let columns: Vec<Column> = GENERATION_COLUMNS.iter().copied().filter(|c| PHYSICAL_KEYS.contains(&c.key)).collect();
    markdown_table(&columns, rows)
}

/// The tracking table: success counts out of the sequence count, TTR in percent, mean errors.
pub fn tracking_table(rows: &[(String, &TrackingSummary)]) -> String {
    let mut s = String::from(
        "| | Succ_cont | Succ_tgt | TTR (%) | E_pos_obj (mm) | E_rot_obj (rad) | E_acc_obj (mm/frame²) | E_vel_obj (mm/frame) | E_pos (mm) | E_rot (rad) | Succ |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for (label, t) in rows {
        let n = t.sequences;
        let ttr = t.ttr.map_or("–".to_string(), |v| format_value(v as f64 * 100.0));
        s.push_str(&format!(
            "| {label} | {}/{n} | {}/{n} | {ttr} | {} | {} | {} | {} | {} | {} | {}/{n} |\n",
            t.succ_cont_count, t.succ_tgt_count,
            format_value(t.e_pos_obj_mm as f64), format_value(t.e_rot_obj_rad as f64),
            format_value(t.e_acc_obj_mm_per_frame2 as f64), format_value(t.e_vel_obj_mm_per_frame as f64),
            format_value(t.e_pos_mm as f64), format_value(t.e_rot_rad as f64), t.succ_count,
        ));
    }
    s
}

/// Three significant decimals for small values, one for large ones.
fn format_value(v: f64) -> String {
    if v.abs() >= 100.0 { format!("{v:.1}") } else { format!("{v:.3}") }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::metrics::GenerationMetrics;

    #[test]
    fn columns_cover_every_generation_metric() {
        let json = serde_json::to_value(GenerationMetrics::default()).expect("serialise");
        let keys: Vec<&str> = json.as_object().expect("object").keys().map(String::as_str).collect();
        assert_eq!(keys.len(), GENERATION_COLUMNS.len());
        for c in GENERATION_COLUMNS {
            assert!(keys.contains(&c.key), "{}", c.key);
        }
    }

    #[test]
    fn table_prints_values_and_dashes() {
        let rows = vec![
            ("pred".to_string(), serde_json::json!({"t_s_mm": 12.3456, "t_obj_mm": 250.0})),
            ("GT".to_string(), serde_json::json!({"fs_mm": 0.5})),
        ];
        let t = generation_table(&rows);
        let lines: Vec<&str> = t.lines().collect();
        assert_eq!(lines.len(), 4);
        assert!(lines[0].contains("T_s (mm)") && lines[0].contains("O_obj (unitless)"));
        assert!(lines[2].starts_with("| pred | 12.346 |") && lines[2].contains("| 250.0 |"), "{}", lines[2]);
        assert!(lines[3].contains("| 0.500 |") && lines[3].starts_with("| GT | – |"), "{}", lines[3]);
    }
}
