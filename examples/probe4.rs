use tlroa::bench::{Scenario, Simulation};
fn main() {
    for plant in ["reduced-order", "averaged"] {
        let toml = format!("converter_id = \"x\"\nduration_s = 0.5\n[system]\npreset = \"paper-eq19\"\n[[fault]]\ninception_s = 0.1\nclearing_s = 0.3\n[plant]\nkind = \"{plant}\"\n");
        let sc = Scenario::from_toml_str(&toml).unwrap();
        let r = Simulation::new(&sc).unwrap().next().unwrap().unwrap();
        println!("{plant}: {:?}\n   truth {:?}", r.sample, r.truth);
        println!("   grid R {} L {}", sc.system.grid.r_ohm, sc.system.grid.l_h);
    }
}
