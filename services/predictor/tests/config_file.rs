//! `deploy/bvip.toml` documents the predictor's settings with their built-in defaults: keep it so.

#[test]
fn deploy_config_holds_the_predictor_defaults() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy/bvip.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let table: toml::Table = toml::from_str(&text).unwrap();
    let predictor: bvip_predictor::Config = table["predictor"].clone().try_into().unwrap();
    assert_eq!(
        predictor,
        bvip_predictor::Config::default(),
        "{}",
        path.display()
    );
    predictor.validate().unwrap();
}
