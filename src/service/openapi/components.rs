//! The service's own components: security, parameters, responses and the schemas of
//! the bodies the service builds (the study, its page, chunks, nodes, problems).

use serde_json::{json, Map, Value};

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
pub(super) fn schemas() -> Map<String, Value> {
    let mut m = Map::new();
    m.insert(
        "Problem".into(),
        json!({
            "type": "object",
            "description": "RFC 9457 problem details.",
            "required": ["type", "title", "status", "detail"],
            "properties": {
                "type": { "type": "string", "format": "uri" },
                "title": { "type": "string" },
                "status": { "type": "integer" },
                "detail": { "type": "string" },
                "errors": {
                    "type": "array",
                    "items": { "$ref": "#/components/schemas/FieldError" }
                },
                "study_status": {
                    "$ref": "#/components/schemas/Status",
                    "description": "In 409 answers of the result route, the study's status."
                }
            }
        }),
    );
    m.insert(
        "FieldError".into(),
        json!({
            "type": "object",
            "required": ["field", "message"],
            "properties": {
                "field": {
                    "type": "string",
                    "description": "JSON path of the field (`vehicle.m_c`, `speeds_mph.step`); \
                        empty for the whole body."
                },
                "message": { "type": "string" }
            }
        }),
    );
    m.insert(
        "Status".into(),
        json!({
            "type": "string",
            "enum": ["queued", "running", "succeeded", "failed", "cancelled"]
        }),
    );
    m.insert(
        "Progress".into(),
        json!({
            "type": "object",
            "required": ["done", "total"],
            "properties": {
                "done": { "type": "integer", "minimum": 0 },
                "total": { "type": "integer", "minimum": 0 },
                "best": {
                    "description": "A running optimization's best design so far (optimize \
                        studies, once the first objective call is done; kept after the end). \
                        Written with the lease renewals, so at most a second or so behind the \
                        search.",
                    "type": ["object", "null"],
                    "required": ["evaluations", "best_objective", "best_design"],
                    "additionalProperties": false,
                    "properties": {
                        "evaluations": {
                            "type": "integer",
                            "minimum": 1,
                            "description": "Objective evaluations so far, over every start."
                        },
                        "best_objective": {
                            "type": "number",
                            "description": "The least objective so far, in the unit of the \
                                study's `objective`."
                        },
                        "best_design": {
                            "type": "object",
                            "description": "The design variables of that evaluation.",
                            "additionalProperties": { "type": "number" }
                        }
                    }
                }
            }
        }),
    );
    m.insert(
        "Links".into(),
        json!({
            "type": "object",
            "required": ["self", "result", "events", "cancel", "chunks"],
            "properties": {
                "self": { "type": "string" },
                "result": { "type": "string" },
                "events": { "type": "string" },
                "cancel": { "type": "string" },
                "chunks": { "type": "string" }
            }
        }),
    );
    m.insert(
        "Accepted".into(),
        json!({
            "type": "object",
            "required": ["id", "status", "links"],
            "properties": {
                "id": { "type": "string", "format": "uuid" },
                "status": { "$ref": "#/components/schemas/Status" },
                "links": { "$ref": "#/components/schemas/Links" }
            }
        }),
    );
    m.insert(
        "Study".into(),
        json!({
            "type": "object",
            "required": [
                "id",
                "kind",
                "status",
                "progress",
                "attempts",
                "error",
                "cancel_requested",
                "created_at",
                "started_at",
                "finished_at",
                "node",
                "links"
            ],
            "properties": {
                "id": { "type": "string", "format": "uuid" },
                "kind": { "$ref": "#/components/schemas/Kind" },
                "status": { "$ref": "#/components/schemas/Status" },
                "progress": { "$ref": "#/components/schemas/Progress" },
                "attempts": {
                    "type": "integer",
                    "description": "Runs started (reruns after a crash count)."
                },
                "error": {
                    "type": ["string", "null"],
                    "description": "Why the study failed (`time limit: ...`, numerical failure, \
                        gave up after N attempts...)."
                },
                "cancel_requested": { "type": "boolean" },
                "created_at": { "type": "string", "format": "date-time" },
                "started_at": { "type": ["string", "null"], "format": "date-time" },
                "finished_at": { "type": ["string", "null"], "format": "date-time" },
                "node": {
                    "type": ["string", "null"],
                    "description": "Id of the node coordinating the study (the last one once it \
                        has ended); see GET /v1/nodes."
                },
                "spec": {
                    "$ref": "#/components/schemas/StudySpec",
                    "description": "The spec as submitted (single study only)."
                },
                "links": { "$ref": "#/components/schemas/Links" },
                "plots": {
                    "type": "array",
                    "description": "The study's SVG plots (single study only; listed from the \
                        spec, served once it has succeeded).",
                    "items": { "$ref": "#/components/schemas/PlotLink" }
                },
                "name": { "type": ["string", "null"], "maxLength": 200 },
                "tags": {
                    "type": "array",
                    "maxItems": 20,
                    "items": { "type": "string", "minLength": 1, "maxLength": 40 }
                },
                "notes": { "type": ["string", "null"], "maxLength": 10000 },
                "downloads": {
                    "type": "object",
                    "description": "Which downloads the study offers, decided from its spec \
                        (single study only): `csv` only when the kind has a table.",
                    "required": ["json", "csv", "report"],
                    "properties": {
                        "json": { "type": "boolean" },
                        "csv": { "type": "boolean" },
                        "report": { "type": "boolean" }
                    }
                }
            }
        }),
    );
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
    m.insert(
        "Verdict".into(),
        json!({
            "type": "object",
            "required": ["ok", "detail"],
            "properties": {
                "ok": {
                    "type": ["boolean", "null"],
                    "description": "Pass / converged; null when the result does not say."
                },
                "detail": { "type": "string" }
            }
        }),
    );
    m.insert(
        "StudySummary".into(),
        json!({
            "type": "object",
            "required": [
                "id",
                "name",
                "tags",
                "kind",
                "status",
                "created_at",
                "inputs",
                "key_numbers",
                "criteria",
                "numerics"
            ],
            "properties": {
                "id": { "type": "string", "format": "uuid" },
                "name": { "type": ["string", "null"] },
                "tags": { "type": "array", "items": { "type": "string" } },
                "notes": { "type": ["string", "null"] },
                "kind": { "$ref": "#/components/schemas/Kind" },
                "status": { "$ref": "#/components/schemas/Status" },
                "created_at": { "type": "string", "format": "date-time" },
                "inputs": {
                    "type": "object",
                    "description": "The effective spec: every default spelled out (vehicle, \
                        track, solver, criteria, …)."
                },
                "key_numbers": {
                    "type": "array",
                    "items": {
                        "type": "object",
                        "required": ["label", "value"],
                        "properties": {
                            "label": {
                                "type": "string",
                                "description": "With its unit, e.g. `peak max |θc| [deg]`."
                            },
                            "value": {}
                        }
                    }
                },
                "criteria": { "$ref": "#/components/schemas/Verdict" },
                "numerics": { "$ref": "#/components/schemas/Verdict" }
            }
        }),
    );
    m.insert(
        "Comparison".into(),
        json!({
            "type": "object",
            "required": ["ids", "studies", "differences", "plots", "links"],
            "properties": {
                "ids": { "type": "array", "items": { "type": "string", "format": "uuid" } },
                "studies": {
                    "type": "array",
                    "items": { "$ref": "#/components/schemas/StudySummary" }
                },
                "differences": {
                    "type": "array",
                    "items": {
                        "type": "object",
                        "required": ["path", "values"],
                        "properties": {
                            "path": { "type": "string", "examples": ["vehicle.c_t"] },
                            "values": {
                                "type": "array",
                                "description": "One value per study (null where it has none)."
                            }
                        }
                    }
                },
                "plots": {
                    "type": "array",
                    "items": { "$ref": "#/components/schemas/PlotLink" }
                },
                "links": {
                    "type": "object",
                    "required": ["self", "report"],
                    "properties": {
                        "self": { "type": "string" },
                        "report": { "type": "string" }
                    }
                }
            }
        }),
    );
    m.insert(
        "Chunk".into(),
        json!({
            "type": "object",
            "required": [
                "batch",
                "index",
                "status",
                "simulations",
                "done",
                "attempts",
                "node",
                "error",
                "created_at",
                "started_at",
                "finished_at",
                "lease_expires_at"
            ],
            "properties": {
                "batch": {
                    "type": "integer",
                    "minimum": 0,
                    "description": "Batch of the study's driver (an optimization has one per iteration)."
                },
                "index": { "type": "integer", "minimum": 0 },
                "status": {
                    "type": "string",
                    "enum": ["queued", "running", "done", "failed", "cancelled"]
                },
                "simulations": { "type": "integer", "minimum": 0 },
                "done": {
                    "type": "integer",
                    "minimum": 0,
                    "description": "Simulations finished in the current run."
                },
                "attempts": {
                    "type": "integer",
                    "minimum": 0,
                    "description": "Runs started; more than 1 after a node died holding the chunk."
                },
                "node": {
                    "type": ["string", "null"],
                    "description": "Id of the node that ran (or runs) the chunk."
                },
                "error": { "type": ["string", "null"] },
                "created_at": { "type": "string", "format": "date-time" },
                "started_at": { "type": ["string", "null"], "format": "date-time" },
                "finished_at": { "type": ["string", "null"], "format": "date-time" },
                "lease_expires_at": { "type": ["string", "null"], "format": "date-time" }
            }
        }),
    );
    m.insert(
        "ChunkList".into(),
        json!({
            "type": "object",
            "required": ["study", "chunks"],
            "properties": {
                "study": { "type": "string", "format": "uuid" },
                "chunks": {
                    "type": "array",
                    "items": { "$ref": "#/components/schemas/Chunk" }
                }
            }
        }),
    );
    m.insert(
        "Node".into(),
        json!({
            "type": "object",
            "required": [
                "id",
                "name",
                "host",
                "pid",
                "role",
                "slots",
                "version",
                "started_at",
                "stopped_at",
                "state",
                "last_heartbeat",
                "studies",
                "chunks"
            ],
            "properties": {
                "id": { "type": "string", "format": "uuid" },
                "name": { "type": "string", "description": "--node-name, or host:pid." },
                "host": { "type": "string" },
                "pid": { "type": "integer" },
                "role": { "type": "string", "enum": ["api", "worker", "api+worker"] },
                "slots": {
                    "type": "integer",
                    "minimum": 0,
                    "description": "Compute slots (chunks run at the same time)."
                },
                "version": { "type": "string" },
                "started_at": { "type": "string", "format": "date-time" },
                "stopped_at": { "type": ["string", "null"], "format": "date-time" },
                "state": { "type": "string", "enum": ["alive", "lost", "stopped"] },
                "last_heartbeat": { "type": "string", "format": "date-time" },
                "studies": {
                    "type": "array",
                    "description": "Ids of the studies the node coordinates now.",
                    "items": { "type": "string" }
                },
                "chunks": {
                    "type": "array",
                    "description": "Chunks the node runs now, as `study/batch/index`.",
                    "items": { "type": "string" }
                }
            }
        }),
    );
    m.insert(
        "NodeList".into(),
        json!({
            "type": "object",
            "required": ["nodes"],
            "properties": {
                "nodes": { "type": "array", "items": { "$ref": "#/components/schemas/Node" } }
            }
        }),
    );
    m.insert(
        "PlotLink".into(),
        json!({
            "type": "object",
            "required": ["name", "title", "url"],
            "properties": {
                "name": { "type": "string", "examples": ["sweep"] },
                "title": { "type": "string" },
                "url": {
                    "type": "string",
                    "examples": ["/v1/studies/3f0c.../plots/sweep.svg"]
                }
            }
        }),
    );
    m.insert(
        "StudyPage".into(),
        json!({
            "type": "object",
            "required": ["items", "next_cursor"],
            "properties": {
                "items": { "type": "array", "items": { "$ref": "#/components/schemas/Study" } },
                "next_cursor": { "type": ["string", "null"] }
            }
        }),
    );
    m.insert(
        "StateEvent".into(),
        json!({
            "type": "object",
            "required": ["id", "status", "progress", "attempts"],
            "properties": {
                "id": { "type": "string" },
                "status": { "$ref": "#/components/schemas/Status" },
                "progress": { "$ref": "#/components/schemas/Progress" },
                "attempts": { "type": "integer" },
                "error": { "type": ["string", "null"] }
            }
        }),
    );
    m
}
