//! `deploy/bvip.toml` documents the planner's settings with their built-in defaults: keep it so.

#[test]
fn deploy_config_holds_the_planner_defaults() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy/bvip.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let table: toml::Table = toml::from_str(&text).unwrap();
    let planner: bvip_planner::Config = table["planner"].clone().try_into().unwrap();
    assert_eq!(
        planner,
        bvip_planner::Config::default(),
        "{}",
        path.display()
    );
    planner.validate().unwrap();
}
