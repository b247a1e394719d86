//! The chain and the model reading as the rig config states them: `[chain]`
//! (the paper's Table 1) and `[model]` (a Zhang–Tak preset plus its
//! switches). They are configuration, so they live here; `model` reads them.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

/// Chain and sprocket data (the paper's Table 1). Every value is rig
/// configuration; nothing here is a constant in code.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChainGeometry {
    /// Pin–bush friction coefficient (tan θN).
    pub mu1: f64,
    /// Bush–roller friction coefficient (tan φ).
    pub mu2: f64,
    /// Inner bush radius R_bi.
    pub r_bi_m: f64,
    /// Inner roller radius R_bo.
    pub r_bo_m: f64,
    /// α_m, the articulation angle used when `theta_from = alpha_m`. Optional
    /// because `theta_from = two_pi_over_n` derives θ from the tooth count.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub theta_rad: Option<f64>,
    /// Teeth on the driving (input) sprocket.
    pub n_s1: u32,
    /// Teeth on the driven (output) sprocket.
    pub n_s2: u32,
    /// Radius of the driving (input) sprocket R_s1, m.
    pub r_s1_m: f64,
    /// Radius of the driven (output) sprocket R_s2, m.
    pub r_s2_m: f64,
    /// σ1: angle between the line to the first seated tooth and the driving
    /// sprocket's coordinate line, rad.
    pub sigma1_rad: f64,
    /// σ2: the same angle on the driven sprocket, rad.
    pub sigma2_rad: f64,
    /// θ_in,1: angle of the first link in contact with the driving sprocket, rad.
    pub theta_in1_rad: f64,
    /// θ_in,2: angle of the first link in contact with the driven sprocket, rad.
    pub theta_in2_rad: f64,
    /// D_chain used when an operating point does not say otherwise.
    pub damping_ns_per_m: f64,
    /// Tooth pressure angle β; `None` means the maximum pressure angle
    /// 35° − 120°/N_s1, which the paper does not list (Kidd 1999, Spicer 2001).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub beta_deg: Option<f64>,
    /// Listed in Table 1 but used by no equation; kept so a config round-trips.
    pub pitch_m: f64,
    /// Listed in Table 1 but used by no equation; kept so a config round-trips.
    pub link_mass_kg: f64,
}

impl ChainGeometry {
    /// Table 1 of Zhang & Tak (2020), with the middle damping value D = 60.
    pub fn table1() -> Self {
        ChainGeometry {
            mu1: 0.11,
            mu2: 0.11,
            r_bi_m: 1.74e-3,
            r_bo_m: 2.83e-3,
            theta_rad: Some(0.19),
            n_s1: 32,
            n_s2: 32,
            r_s1_m: 62.43e-3,
            r_s2_m: 62.43e-3,
            sigma1_rad: 3.09,
            sigma2_rad: 1.52,
            theta_in1_rad: 0.00012,
            theta_in2_rad: 0.00012,
            damping_ns_per_m: 60.0,
            beta_deg: None,
            pitch_m: 12.7e-3,
            link_mass_kg: 0.0024,
        }
    }

    /// 35° − 120°/N_s1.
    pub fn max_pressure_angle_deg(&self) -> f64 {
        35.0 - 120.0 / f64::from(self.n_s1)
    }
}

/// Which reading of the printed equations to use (docs/model.md, "Interpretation
/// presets"). They differ only in the articulation rate and in the unit of σ̇.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Preset {
    /// Articulation rate N_s1·ω1, σ̇ in rev/s: reproduces Figs. 6–7 best.
    #[default]
    #[serde(rename = "zhang-tak-2020")]
    ZhangTak2020,
    /// Every equation as printed, SI throughout (σ̇ in rad/s).
    #[serde(rename = "literal-si")]
    LiteralSi,
    /// One articulation per tooth per revolution (N_s1·ω1/2π), σ̇ in rad/s.
    #[serde(rename = "per-revolution")]
    PerRevolution,
}

impl Preset {
    /// Every preset, in the order error messages list them; parsing looks names up here.
    pub const ALL: [Preset; 3] = [
        Preset::ZhangTak2020,
        Preset::LiteralSi,
        Preset::PerRevolution,
    ];

    /// The preset's config spelling (`preset = "..."`).
    pub fn as_str(self) -> &'static str {
        match self {
            Preset::ZhangTak2020 => "zhang-tak-2020",
            Preset::LiteralSi => "literal-si",
            Preset::PerRevolution => "per-revolution",
        }
    }
}

impl fmt::Display for Preset {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A preset name that is none of [`Preset::ALL`].
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown preset '{0}', expected one of: zhang-tak-2020, literal-si, per-revolution")]
pub struct UnknownPreset(pub String);

impl FromStr for Preset {
    type Err = UnknownPreset;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Preset::ALL
            .into_iter()
            .find(|p| p.as_str() == s)
            .ok_or_else(|| UnknownPreset(s.to_owned()))
    }
}

/// How the normal force follows from the tension: cos θN = 1/√(1+μ²) as
/// printed, or 1/(1+μ²) as some restatements of the model write it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ContactFactor {
    /// cos θN = 1/√(1+μ²), as printed (the default).
    #[default]
    Sqrt,
    /// cos θN = 1/(1+μ²).
    Square,
}

/// Where the articulation angle θ comes from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ThetaFrom {
    /// Table 1's α_m (`ChainGeometry::theta_rad`).
    #[default]
    AlphaM,
    /// 2π/N_s1, what α_m approximates.
    TwoPiOverN,
}

/// Where β comes from. In config either the string `"max_pressure_angle"` or a
/// number of degrees, so a study can pin β without editing the rig geometry.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum Beta {
    /// `ChainGeometry::beta_deg` if the rig gives one, else 35° − 120°/N_s1.
    #[default]
    MaxPressureAngle,
    /// This value, overriding the rig geometry.
    Degrees(f64),
}

impl Serialize for Beta {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Beta::MaxPressureAngle => s.serialize_str("max_pressure_angle"),
            Beta::Degrees(d) => s.serialize_f64(*d),
        }
    }
}

impl<'de> Deserialize<'de> for Beta {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct BetaVisitor;
        impl serde::de::Visitor<'_> for BetaVisitor {
            type Value = Beta;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("\"max_pressure_angle\" or a pressure angle in degrees")
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<Beta, E> {
                if v == "max_pressure_angle" {
                    Ok(Beta::MaxPressureAngle)
                } else {
                    Err(E::invalid_value(serde::de::Unexpected::Str(v), &self))
                }
            }
            fn visit_f64<E: serde::de::Error>(self, v: f64) -> Result<Beta, E> {
                Ok(Beta::Degrees(v))
            }
            // TOML and JSON hand `beta = 30` over as an integer.
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<Beta, E> {
                Ok(Beta::Degrees(v as f64))
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<Beta, E> {
                Ok(Beta::Degrees(v as f64))
            }
        }
        d.deserialize_any(BetaVisitor)
    }
}

/// Where the tight-span tension Tc comes from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TensionFrom {
    /// Tc = T_out / R_s2, as the paper does.
    #[default]
    Output,
    /// Tc = T_in / R_s1; the output torque then follows from the losses.
    Input,
}

/// Which predictor the comparison uses: the Zhang–Tak equations, an
/// efficiency map (a table), or the multibody simulation (docs/multibody.md).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ModelKind {
    /// The Zhang–Tak equations (docs/model.md).
    #[default]
    Analytical,
    /// An efficiency map read from a table, bilinear in speed × torque.
    Map,
    /// The multibody chain-drive simulation (docs/multibody.md).
    Multibody,
}

impl ModelKind {
    /// The kind's config spelling (`kind = "..."`).
    pub fn as_str(self) -> &'static str {
        match self {
            ModelKind::Analytical => "analytical",
            ModelKind::Map => "map",
            ModelKind::Multibody => "multibody",
        }
    }
}

/// What a link is (docs/multibody.md §1): a rigid body (x, y, φ) with bushings
/// at its pins, or point masses at the pins, the cheaper variant the
/// validation was fitted on.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LinkModel {
    /// Point masses at the pins (the default; §7's expected figures come from it).
    #[default]
    PointMass,
    /// Rigid links (x, y, φ) with bushings at their pins.
    Rigid,
}

impl LinkModel {
    /// The link model's config and command-line spelling.
    pub fn as_str(self) -> &'static str {
        match self {
            LinkModel::PointMass => "point-mass",
            LinkModel::Rigid => "rigid",
        }
    }
}

/// The reading of the model: a preset plus the switches of docs/model.md
/// "Further switches". Every key is optional in config.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ModelOptions {
    /// The predictor (`kind = "analytical" | "map" | "multibody"`); the
    /// other keys are the analytical model's reading.
    pub kind: ModelKind,
    /// The interpretation preset (articulation rate and unit of σ̇).
    pub preset: Preset,
    /// How the normal force follows from the tension.
    pub contact_factor: ContactFactor,
    /// Where θ comes from.
    pub theta_from: ThetaFrom,
    /// Where the pressure angle β comes from.
    pub beta: Beta,
    /// Whether Tc follows from the output or the input torque.
    pub tension_from: TensionFrom,
    /// The multibody model's links (`multibody_links = "point-mass" |
    /// "rigid"`), when `kind = "multibody"`.
    pub multibody_links: LinkModel,
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::de::IntoDeserializer;
    use serde::de::value::{Error as DeError, F64Deserializer, MapDeserializer, StrDeserializer};

    #[test]
    fn serde_names_are_the_documented_config_strings() {
        for preset in Preset::ALL {
            assert_eq!(preset.as_str().parse::<Preset>().unwrap(), preset);
            let de: StrDeserializer<DeError> = preset.as_str().into_deserializer();
            assert_eq!(Preset::deserialize(de).unwrap(), preset);
        }
        assert_eq!(Preset::default(), Preset::ZhangTak2020);
        let e = "zhang-tak".parse::<Preset>().unwrap_err();
        assert_eq!(
            e.to_string(),
            "unknown preset 'zhang-tak', expected one of: zhang-tak-2020, literal-si, per-revolution"
        );

        let options = |pairs: Vec<(&'static str, &'static str)>| {
            ModelOptions::deserialize(MapDeserializer::<_, DeError>::new(pairs.into_iter()))
        };
        assert_eq!(options(vec![]).unwrap(), ModelOptions::default());
        let all = options(vec![
            ("preset", "per-revolution"),
            ("contact_factor", "square"),
            ("theta_from", "two_pi_over_n"),
            ("beta", "max_pressure_angle"),
            ("tension_from", "input"),
            ("multibody_links", "rigid"),
        ])
        .unwrap();
        assert_eq!(
            all,
            ModelOptions {
                kind: ModelKind::Analytical,
                preset: Preset::PerRevolution,
                contact_factor: ContactFactor::Square,
                theta_from: ThetaFrom::TwoPiOverN,
                beta: Beta::MaxPressureAngle,
                tension_from: TensionFrom::Input,
                multibody_links: LinkModel::Rigid,
            }
        );
        let e = options(vec![("multibody_links", "rigid-body")]).unwrap_err();
        assert!(
            e.to_string().contains("expected `point-mass` or `rigid`"),
            "multibody_links error names the choices: {e}"
        );
        let defaults = options(vec![
            ("contact_factor", "sqrt"),
            ("theta_from", "alpha_m"),
            ("tension_from", "output"),
        ])
        .unwrap();
        assert_eq!(defaults, ModelOptions::default());
        let e = options(vec![("presets", "literal-si")]).unwrap_err();
        assert!(e.to_string().contains("unknown field `presets`"), "{e}");
        let e = options(vec![("theta_from", "alpha-m")]).unwrap_err();
        assert!(e.to_string().contains("alpha-m"), "{e}");

        let de: F64Deserializer<DeError> = 30.5.into_deserializer();
        assert_eq!(Beta::deserialize(de).unwrap(), Beta::Degrees(30.5));
        let de: serde::de::value::I64Deserializer<DeError> = 30i64.into_deserializer();
        assert_eq!(Beta::deserialize(de).unwrap(), Beta::Degrees(30.0));
        let de: StrDeserializer<DeError> = "maximum".into_deserializer();
        assert!(Beta::deserialize(de).is_err());

        let geometry = ChainGeometry::deserialize(MapDeserializer::<_, DeError>::new(
            vec![("mu_1", 0.11)].into_iter(),
        ))
        .unwrap_err();
        assert!(
            geometry.to_string().contains("unknown field `mu_1`"),
            "{geometry}"
        );
    }
}
