//! `WithImage<P>`: a route's body as one image field `image` beside the parameters `P`.
//!
//! A filter route's parameters live in one `*Params` struct (strict: `deny_unknown_fields`)
//! with its limits and its request-to-kernel mapping; the route's body is
//! `WithImage<XParams>` and a `/v1/pipeline` step is the same `XParams`, so a step accepts
//! exactly what the route accepts. On the wire the body is flat (`{"image": ..., "sigma": 3}`):
//! deserialisation takes `image` out of the object and hands every other key to `P`, so
//! unknown fields and their paths are reported as for any strict struct.

use std::borrow::Cow;
use std::marker::PhantomData;

use serde::de::{self, DeserializeSeed, IntoDeserializer, MapAccess, Visitor};
use serde::{Deserialize, Deserializer};
use utoipa::openapi::RefOr;
use utoipa::openapi::schema::{Object, Schema};
use utoipa::{PartialSchema, ToSchema};

use crate::http::codec::ImageInput;
use crate::http::limits::{FieldLimit, Limited};

/// A body of `image` and the parameters `P`.
#[derive(Debug)]
pub struct WithImage<P> {
    /// The input image.
    pub image: ImageInput,
    /// Every other field.
    pub params: P,
}

impl<'de, P: Deserialize<'de>> Deserialize<'de> for WithImage<P> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Body<P>(PhantomData<P>);
        impl<'de, P: Deserialize<'de>> Visitor<'de> for Body<P> {
            type Value = WithImage<P>;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("an object with an `image` field")
            }
            fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<Self::Value, A::Error> {
                let mut image = None;
                let params = P::deserialize(de::value::MapAccessDeserializer::new(TakeImage {
                    inner: map,
                    image: &mut image,
                }))?;
                let image = image.ok_or_else(|| de::Error::missing_field("image"))?;
                Ok(WithImage { image, params })
            }
        }
        d.deserialize_map(Body(PhantomData))
    }
}

/// The body's entries without `image`, which goes into `image`.
struct TakeImage<'a, A> {
    inner: A,
    image: &'a mut Option<ImageInput>,
}

impl<'de, A: MapAccess<'de>> MapAccess<'de> for TakeImage<'_, A> {
    type Error = A::Error;

    fn next_key_seed<K: DeserializeSeed<'de>>(
        &mut self,
        seed: K,
    ) -> Result<Option<K::Value>, A::Error> {
        while let Some(key) = self.inner.next_key::<String>()? {
            if key != "image" {
                return seed.deserialize(key.into_deserializer()).map(Some);
            }
            if self.image.is_some() {
                return Err(de::Error::duplicate_field("image"));
            }
            *self.image = Some(self.inner.next_value()?);
        }
        Ok(None)
    }

    fn next_value_seed<V: DeserializeSeed<'de>>(&mut self, seed: V) -> Result<V::Value, A::Error> {
        self.inner.next_value_seed(seed)
    }
}

impl<P: ToSchema> PartialSchema for WithImage<P> {
    /// `P`'s object schema with `image` as its first, required property.
    fn schema() -> RefOr<Schema> {
        let RefOr::T(Schema::Object(params)) = P::schema() else {
            return P::schema();
        };
        let mut obj = Object::with_type(utoipa::openapi::schema::Type::Object);
        obj.description = params.description.clone();
        obj.properties.insert(
            "image".into(),
            RefOr::Ref(utoipa::openapi::Ref::from_schema_name(ImageInput::name())),
        );
        obj.required.push("image".into());
        for (k, v) in params.properties {
            obj.properties.insert(k, v);
        }
        obj.required.extend(params.required);
        obj.additional_properties = params.additional_properties;
        RefOr::T(Schema::Object(obj))
    }
}

impl<P: ToSchema> ToSchema for WithImage<P> {
    /// `XOptions` gives `XRequest`.
    fn name() -> Cow<'static, str> {
        let n = P::name();
        Cow::Owned(format!(
            "{}Request",
            n.strip_suffix("Options").unwrap_or(&n)
        ))
    }

    fn schemas(schemas: &mut Vec<(String, RefOr<Schema>)>) {
        schemas.push((P::name().into_owned(), P::schema()));
        P::schemas(schemas);
    }
}

impl<P: Limited> Limited for WithImage<P> {
    const LIMITS: &'static [FieldLimit] = P::LIMITS;
    const ONE_OF: &'static [&'static [&'static str]] = P::ONE_OF;
    const AT_MOST_ONE: &'static [&'static [&'static str]] = P::AT_MOST_ONE;
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, Deserialize, ToSchema)]
    #[serde(deny_unknown_fields)]
    struct DemoOptions {
        sigma: f32,
        #[serde(default)]
        size: Option<usize>,
    }

    fn parse(s: &str) -> Result<WithImage<DemoOptions>, String> {
        serde_path_to_error::deserialize(&mut serde_json::Deserializer::from_str(s))
            .map_err(|e| format!("{} at {}", e.inner(), e.path()))
    }

    #[test]
    fn image_and_params_from_one_flat_object() {
        let b = parse(r#"{"sigma": 2, "image": {"data": "AAAA"}, "size": 3}"#).unwrap();
        assert_eq!(b.params.sigma, 2.0);
        assert_eq!(b.params.size, Some(3));
        assert_eq!(b.image.data.as_deref(), Some("AAAA"));
    }

    #[test]
    fn unknown_missing_and_bad_fields_name_their_path() {
        let e = parse(r#"{"image": {"data": "AAAA"}, "sigma": 1, "sigmaa": 2}"#).unwrap_err();
        assert!(e.contains("unknown field `sigmaa`"), "{e}");
        let e = parse(r#"{"sigma": 1}"#).unwrap_err();
        assert!(e.contains("missing field `image`"), "{e}");
        let e = parse(r#"{"image": {"data": "AAAA"}}"#).unwrap_err();
        assert!(e.contains("missing field `sigma`"), "{e}");
        let e = parse(r#"{"image": {"data": "AAAA"}, "sigma": 1, "size": -1}"#).unwrap_err();
        assert!(e.ends_with("at size"), "{e}");
    }

    #[test]
    fn schema_is_the_params_plus_a_required_image() {
        assert_eq!(WithImage::<DemoOptions>::name(), "DemoRequest");
        let v = serde_json::to_value(WithImage::<DemoOptions>::schema()).unwrap();
        let props: Vec<&String> = v["properties"].as_object().unwrap().keys().collect();
        assert_eq!(props, ["image", "sigma", "size"]);
        assert_eq!(v["required"], serde_json::json!(["image", "sigma"]));
        assert_eq!(v["additionalProperties"], serde_json::json!(false));
    }
}
