//! The service's own components: security, parameters, responses and the schemas of
//! the bodies the service builds (the study, its page, chunks, nodes, problems), derived
//! from their types.

use schemars::SchemaGenerator;
use serde_json::{json, Map, Value};

use crate::service::problem::Problem;
use crate::service::routes::compare::Comparison;
use crate::service::routes::events::StateEvent;
use crate::service::routes::nodes::{Chunks, Nodes};
use crate::service::routes::studies::{Accepted, Page, StudyView};

/// The document's head: `openapi`, `info`, `servers`, `security`, `tags`.
pub(super) fn head() -> Value {
    json!({
        "openapi": "3.1.0",
        "info": {
            "title": "rockstudy batch-study service",
            "version": "0.1.0",
            "summary": "Freight-car rocking simulations as durable batch jobs.",
            "description": "Submit a study spec (the same JSON `rockstudy run` takes), poll or \
                stream its progress, and fetch the result as JSON or CSV. Studies are stored in \
                SQLite (one server) or in a PostgreSQL database shared by any number of nodes, \
                and survive restarts. Sweeps, sensitivity studies, Monte Carlo runs and \
                optimizations are fanned out in chunks that any worker node runs (`GET \
                /v1/studies/{id}/chunks`, `GET /v1/nodes`).\n\
                \n\
                Errors are RFC 9457 problem details (`application/problem+json`); validation \
                failures list every offending field as `{field, message}` with the JSON path of \
                the field. Malformed JSON syntax is 400; a body that is JSON but not a valid \
                spec (wrong type, unknown field, unknown kind, out-of-range value) is 422.\n\
                \n\
                Browser clients (a dashboard) need their origin allowed with `--cors-origin`.\n\
                \n\
                Durability: a 202 from `POST /v1/studies` means the study is committed; from \
                then on it is readable and reaches a terminal state. A storage fault (disk \
                full, database read-only, locked, unreachable or restarting) is a 503 problem \
                with `Retry-After` on any route, never a 202 and never a 500; nothing was \
                changed, and the server recovers by itself once the fault is gone. 500 is left \
                for defects and corrupt data. A method the route does not have is 405.\n\
                \n\
                Limits: a request head must arrive within `--header-timeout-s` of its first \
                byte, a body within `--body-timeout-s` (408); idle connections close after \
                `--keep-alive-s`; at most `--max-connections` are open (a busy server answers a \
                new one 503) and `--max-streams-per-client` event streams per client address \
                (429).\n\
                \n\
                When the server has a token, every `/v1` route except `GET \
                /v1/vehicles/default`, `GET /v1/vehicles/{preset}` and `GET /v1/examples` needs \
                `Authorization: Bearer <token>`.",
            "license": { "name": "MIT" }
        },
        "servers": [{ "url": "http://127.0.0.1:8080" }],
        "security": [{}, { "bearer": [] }],
        "tags": [
            { "name": "studies" },
            { "name": "reference" },
            { "name": "operations" },
            { "name": "cluster" },
            { "name": "dashboard" }
        ]
    })
}

/// `components.securitySchemes`.
pub(super) fn security_schemes() -> Value {
    json!({ "bearer": { "type": "http", "scheme": "bearer" } })
}

/// `components.parameters`.
pub(super) fn parameters() -> Value {
    json!({
        "Id": {
            "name": "id",
            "in": "path",
            "required": true,
            "description": "Study id (UUID), or a unique prefix of one of at least 8 characters \
                (the short ids the dashboard shows; any case). No match is 404, a prefix of \
                several ids 409 (`ambiguous-id`).",
            "schema": { "type": "string" }
        },
        "Ids": {
            "name": "ids",
            "in": "query",
            "required": true,
            "description": "2 to 8 study ids (or unique prefixes of at least 8 characters), \
                comma-separated.",
            "schema": { "type": "string" }
        }
    })
}

/// `components.responses`.
pub(super) fn responses() -> Value {
    json!({
        "BadRequest": {
            "description": "Malformed JSON syntax, or an invalid query parameter (`bad-query`) \
                or header (`bad-header`, e.g. `Idempotency-Key`); `errors` names it.",
            "content": {
                "application/problem+json": {
                    "schema": { "$ref": "#/components/schemas/Problem" }
                }
            }
        },
        "Unauthorized": {
            "description": "A token is configured and the request has no valid `Authorization: \
                Bearer` header.",
            "headers": { "WWW-Authenticate": { "schema": { "type": "string" } } },
            "content": {
                "application/problem+json": {
                    "schema": { "$ref": "#/components/schemas/Problem" }
                }
            }
        },
        "NotFound": {
            "description": "No study with this id.",
            "content": {
                "application/problem+json": {
                    "schema": { "$ref": "#/components/schemas/Problem" }
                }
            }
        },
        "PayloadTooLarge": {
            "description": "The body is larger than the configured limit (`--body-limit-bytes`).",
            "content": {
                "application/problem+json": {
                    "schema": { "$ref": "#/components/schemas/Problem" }
                }
            }
        },
        "UnsupportedMediaType": {
            "description": "The content type is not `application/json` (or `application/*+json`).",
            "content": {
                "application/problem+json": {
                    "schema": { "$ref": "#/components/schemas/Problem" }
                }
            }
        },
        "InvalidSpec": {
            "description": "The body is JSON but not a valid spec: wrong shape or type, unknown \
                field or kind, out-of-range or inconsistent values, or more simulations than \
                the service allows (`--max-simulations`). `errors` names every offending field.",
            "content": {
                "application/problem+json": {
                    "schema": { "$ref": "#/components/schemas/Problem" }
                }
            }
        },
        "QueueFull": {
            "description": "The queue holds `--queue-limit` studies; retry after `Retry-After` \
                seconds.",
            "headers": { "Retry-After": { "schema": { "type": "integer" } } },
            "content": {
                "application/problem+json": {
                    "schema": { "$ref": "#/components/schemas/Problem" }
                }
            }
        },
        "Internal": {
            "description": "A defect or corrupt data (never a storage fault); the server log \
                names the cause.",
            "content": {
                "application/problem+json": {
                    "schema": { "$ref": "#/components/schemas/Problem" }
                }
            }
        },
        "RequestTimeout": {
            "description": "The request body did not arrive within `--body-timeout-s`.",
            "content": {
                "application/problem+json": {
                    "schema": { "$ref": "#/components/schemas/Problem" }
                }
            }
        },
        "Unavailable": {
            "description": "The database cannot serve the request now (`unavailable`: disk \
                full, read-only, I/O error, locked, unreachable or restarting), or every \
                connection of the server is busy; nothing was changed. Retry after \
                `Retry-After` seconds.",
            "headers": { "Retry-After": { "schema": { "type": "integer" } } },
            "content": {
                "application/problem+json": {
                    "schema": { "$ref": "#/components/schemas/Problem" }
                }
            }
        },
        "TooManyStreams": {
            "description": "This client address holds `--max-streams-per-client` event streams \
                (`too-many-streams`); retry after `Retry-After` seconds.",
            "headers": { "Retry-After": { "schema": { "type": "integer" } } },
            "content": {
                "application/problem+json": {
                    "schema": { "$ref": "#/components/schemas/Problem" }
                }
            }
        }
    })
}

/// The schemas of the bodies the service itself builds, by name.
/// The service's own bodies: derived from their types (`schemars`, as they are written),
/// except `StudyLabels`, which is no type of its own: the labels are taken out of a POST
/// body by hand before the spec is parsed (`routes::studies`).
pub(super) fn schemas(gen: &mut SchemaGenerator) -> Map<String, Value> {
    let _ = gen.subschema_for::<Problem>();
    let _ = gen.subschema_for::<Accepted>();
    let _ = gen.subschema_for::<StudyView>();
    let _ = gen.subschema_for::<Page>();
    let _ = gen.subschema_for::<Comparison>();
    let _ = gen.subschema_for::<Chunks>();
    let _ = gen.subschema_for::<Nodes>();
    let _ = gen.subschema_for::<StateEvent>();
    let mut m = gen.take_definitions(true);
    m.insert(
        "StudyLabels".into(),
        json!({
            "type": "object",
            "additionalProperties": false,
            "properties": {
                "name": { "type": ["string", "null"], "maxLength": 200 },
                "tags": {
                    "type": ["array", "null"],
                    "maxItems": 20,
                    "items": { "type": "string", "minLength": 1, "maxLength": 40 }
                },
                "notes": { "type": ["string", "null"], "maxLength": 10000 }
            }
        }),
    );
    m
}
