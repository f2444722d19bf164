use std::sync::Arc;
use tlroa::bench::{Scenario, Simulation};
use tlroa::model::Settings;
use tlroa::monitor::{Event, Monitor, MonitorConfig};
use tlroa::table::TlroaTable;
fn main() {
    let s = Settings::preset("paper-eq19").unwrap();
    let t = Arc::new(TlroaTable::compute(&s.system(), &s.scenario(), &|_| {}).unwrap());
    for plant in ["reduced-order", "averaged"] {
        for c in [0.30, 0.38, 0.40, 0.42, 0.45, 0.50] {
            let toml = format!("converter_id = \"x\"\nduration_s = 4.0\n[system]\npreset = \"paper-eq19\"\n[[fault]]\ninception_s = 0.1\nclearing_s = {}\nramp_ka_per_s = 28.4\n[plant]\nkind = \"{plant}\"\n", 0.1 + c);
            let sc = Scenario::from_toml_str(&toml).unwrap();
            let mut m = Monitor::new(t.clone(), MonitorConfig::default());
            let mut sim = Simulation::new(&sc).unwrap();
            let mut lines = vec![];
            let mut truth_at_clear = None;
            for r in sim.by_ref() {
                let r = r.unwrap();
                if (r.sample.time - (0.1 + c - 1e-4)).abs() < 5e-5 { truth_at_clear = Some((r.truth.delta_rad, r.truth.omega_rad_s)); }
                let out = m.push(&r.sample.to_measurement());
                if let (Some(e), Some(tr)) = (&out.estimate, truth_at_clear) { if (r.sample.time - (0.1 + c - 1e-4)).abs() < 5e-5 { lines.push(format!("est δ {:.4} ω {:.3} | true δ {:.4} ω {:.3}", e.delta_rad, e.omega_rad_s, tlroa::model::pll::wrap_angle(tr.0), tr.1)); } }
                for e in out.events { match e { Event::FaultCleared { predicted_stable_ramps_a_per_s, .. } => lines.push(format!("pred {:?}", predicted_stable_ramps_a_per_s)), Event::Settled{t_s,..} => lines.push(format!("settled {t_s:.3}")), Event::LostSync{t_s,..} => lines.push(format!("LOST {t_s:.3}")), _ => {} } }
            }
            let o = sim.outcome();
            println!("{plant} {c}: {} | bench: {:?}", lines.join("; "), o.faults[0].time_limited_stable());
        }
    }
}
