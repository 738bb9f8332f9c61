//! Operations on studies: submit, list, read, follow, cancel, and their results, reports,
//! chunks and plots.

use serde_json::{json, Value};

/// `/v1/studies`
pub(super) fn v1_studies() -> Value {
    json!({
        "post": {
            "tags": ["studies"],
            "operationId": "createStudy",
            "summary": "Submit a study",
            "description": "Validates the spec fully, commits it to the queue, then answers \
                202: a 202 means the study is committed. A storage fault is 503 with \
                `Retry-After` (nothing stored). With an `Idempotency-Key`, a retried POST with \
                the same spec (compared by meaning: `15` and `15.0`, key order and spelled-out \
                defaults do not matter) returns the same study (header `Idempotent-Replayed: \
                true`); the same key with a spec of another meaning is 422. Retry a 503 with \
                the same key: on PostgreSQL a connection lost during the commit may have stored \
                the study, and the key then finds it.\n\
                \n\
                Beside the spec the object may carry the study's labels, which are not part of \
                the spec (they are taken out before it is parsed and stored apart; see \
                `StudyLabels`): `name` (a string of at most 200 characters), `tags` (at most 20 \
                strings of 1 to 40 characters) and `notes` (at most 10 000 characters). A bad \
                label is 422 naming the field and its range, with every spec error of the same \
                body.",
            "security": [{ "bearer": [] }, {}],
            "parameters": [
                {
                    "name": "Idempotency-Key",
                    "in": "header",
                    "required": false,
                    "schema": { "type": "string", "minLength": 1, "maxLength": 255 }
                }
            ],
            "requestBody": {
                "required": true,
                "content": {
                    "application/json": {
                        "schema": { "$ref": "#/components/schemas/StudySpec" },
                        "examples": {
                            "simulate": {
                                "value": {
                                    "kind": "simulate",
                                    "model": "mcm",
                                    "speed_mph": 15,
                                    "duration_s": 15
                                }
                            },
                            "sweep": {
                                "value": {
                                    "kind": "sweep",
                                    "model": "mcm",
                                    "speeds_mph": { "from": 8, "to": 25, "step": 0.5 },
                                    "duration_s": 20
                                }
                            }
                        }
                    }
                }
            },
            "responses": {
                "202": {
                    "description": "Accepted and committed to the queue.",
                    "headers": {
                        "Location": {
                            "description": "URL of the study.",
                            "schema": { "type": "string" }
                        },
                        "Idempotent-Replayed": {
                            "description": "`true` when an earlier submission with the same \
                                Idempotency-Key is returned.",
                            "schema": { "type": "string" }
                        }
                    },
                    "content": {
                        "application/json": {
                            "schema": { "$ref": "#/components/schemas/Accepted" }
                        }
                    }
                },
                "400": { "$ref": "#/components/responses/BadRequest" },
                "401": { "$ref": "#/components/responses/Unauthorized" },
                "408": { "$ref": "#/components/responses/RequestTimeout" },
                "413": { "$ref": "#/components/responses/PayloadTooLarge" },
                "415": { "$ref": "#/components/responses/UnsupportedMediaType" },
                "422": { "$ref": "#/components/responses/InvalidSpec" },
                "429": { "$ref": "#/components/responses/QueueFull" },
                "500": { "$ref": "#/components/responses/Internal" },
                "503": { "$ref": "#/components/responses/Unavailable" }
            }
        },
        "get": {
            "tags": ["studies"],
            "operationId": "listStudies",
            "summary": "List studies, newest first",
            "security": [{ "bearer": [] }, {}],
            "parameters": [
                {
                    "name": "status",
                    "in": "query",
                    "required": false,
                    "schema": { "$ref": "#/components/schemas/Status" }
                },
                {
                    "name": "kind",
                    "in": "query",
                    "required": false,
                    "schema": { "$ref": "#/components/schemas/Kind" }
                },
                {
                    "name": "limit",
                    "in": "query",
                    "required": false,
                    "schema": {
                        "type": "integer",
                        "minimum": 1,
                        "maximum": 500,
                        "default": 50
                    }
                },
                {
                    "name": "cursor",
                    "in": "query",
                    "required": false,
                    "description": "The `next_cursor` of the previous page.",
                    "schema": { "type": "string" }
                },
                {
                    "name": "name",
                    "in": "query",
                    "required": false,
                    "description": "Only studies whose name contains this text (ASCII case-insensitive).",
                    "schema": { "type": "string", "maxLength": 200 }
                },
                {
                    "name": "tag",
                    "in": "query",
                    "required": false,
                    "description": "Only studies with this tag.",
                    "schema": { "type": "string", "maxLength": 40 }
                }
            ],
            "responses": {
                "200": {
                    "description": "One page.",
                    "content": {
                        "application/json": {
                            "schema": { "$ref": "#/components/schemas/StudyPage" }
                        }
                    }
                },
                "400": { "$ref": "#/components/responses/BadRequest" },
                "401": { "$ref": "#/components/responses/Unauthorized" },
                "503": { "$ref": "#/components/responses/Unavailable" }
            }
        }
    })
}

/// `/v1/studies/{id}`
pub(super) fn v1_studies_id() -> Value {
    json!({
        "parameters": [{ "$ref": "#/components/parameters/Id" }],
        "get": {
            "tags": ["studies"],
            "operationId": "getStudy",
            "summary": "Status, progress, timestamps, attempts, error and spec of a study",
            "security": [{ "bearer": [] }, {}],
            "responses": {
                "200": {
                    "description": "The study.",
                    "content": {
                        "application/json": {
                            "schema": { "$ref": "#/components/schemas/Study" }
                        }
                    }
                },
                "401": { "$ref": "#/components/responses/Unauthorized" },
                "404": { "$ref": "#/components/responses/NotFound" },
                "503": { "$ref": "#/components/responses/Unavailable" }
            }
        },
        "delete": {
            "tags": ["studies"],
            "operationId": "deleteStudy",
            "summary": "Delete a study and its result (a running study is stopped first)",
            "security": [{ "bearer": [] }, {}],
            "responses": {
                "204": { "description": "Deleted." },
                "401": { "$ref": "#/components/responses/Unauthorized" },
                "404": { "$ref": "#/components/responses/NotFound" },
                "503": { "$ref": "#/components/responses/Unavailable" }
            }
        },
        "patch": {
            "tags": ["studies"],
            "operationId": "patchStudyLabels",
            "summary": "Edit a study's name, tags and notes",
            "description": "A JSON merge-patch (RFC 7396) of the labels only: members `name`, \
                `tags`, `notes` (`null` clears one; missing ones stay). Any other member is 422 \
                naming it: the spec of a study never changes once submitted.",
            "security": [{ "bearer": [] }, {}],
            "requestBody": {
                "required": true,
                "content": {
                    "application/merge-patch+json": {
                        "schema": { "$ref": "#/components/schemas/StudyLabels" }
                    },
                    "application/json": {
                        "schema": { "$ref": "#/components/schemas/StudyLabels" }
                    }
                }
            },
            "responses": {
                "200": {
                    "description": "The study after the change.",
                    "content": {
                        "application/json": {
                            "schema": { "$ref": "#/components/schemas/Study" }
                        }
                    }
                },
                "400": { "$ref": "#/components/responses/BadRequest" },
                "401": { "$ref": "#/components/responses/Unauthorized" },
                "404": { "$ref": "#/components/responses/NotFound" },
                "415": { "$ref": "#/components/responses/UnsupportedMediaType" },
                "422": { "$ref": "#/components/responses/InvalidSpec" },
                "503": { "$ref": "#/components/responses/Unavailable" }
            }
        }
    })
}

/// `/v1/studies/{id}/result`
pub(super) fn v1_studies_id_result() -> Value {
    json!({
        "parameters": [{ "$ref": "#/components/parameters/Id" }],
        "get": {
            "tags": ["studies"],
            "operationId": "getStudyResult",
            "summary": "The result document (JSON), or its table as CSV",
            "description": "CSV with `?format=csv` or an `Accept` that prefers it (`text/csv`, \
                `text/*`; q-values are weighed, JSON wins a tie, no `Accept` is JSON). Large \
                results are sent in pieces and decoded at most `--heavy-reads` at a time \
                (further reads wait their turn).",
            "security": [{ "bearer": [] }, {}],
            "parameters": [
                {
                    "name": "format",
                    "in": "query",
                    "required": false,
                    "schema": { "type": "string", "enum": ["json", "csv"] }
                }
            ],
            "responses": {
                "200": {
                    "description": "The result.",
                    "content": {
                        "application/json": {
                            "schema": { "$ref": "#/components/schemas/Result" }
                        },
                        "text/csv": { "schema": { "type": "string" } }
                    }
                },
                "400": { "$ref": "#/components/responses/BadRequest" },
                "401": { "$ref": "#/components/responses/Unauthorized" },
                "404": { "$ref": "#/components/responses/NotFound" },
                "406": {
                    "description": "The result has no table (CSV asked), or neither JSON nor \
                        CSV is acceptable.",
                    "content": {
                        "application/problem+json": {
                            "schema": { "$ref": "#/components/schemas/Problem" }
                        }
                    }
                },
                "409": {
                    "description": "The study has not succeeded (the detail names its status).",
                    "content": {
                        "application/problem+json": {
                            "schema": { "$ref": "#/components/schemas/Problem" }
                        }
                    }
                },
                "503": { "$ref": "#/components/responses/Unavailable" }
            }
        }
    })
}

/// `/v1/studies/{id}/events`
pub(super) fn v1_studies_id_events() -> Value {
    json!({
        "parameters": [{ "$ref": "#/components/parameters/Id" }],
        "get": {
            "tags": ["studies"],
            "operationId": "streamStudyEvents",
            "summary": "Server-Sent Events of state changes and progress",
            "description": "`event: state` on every status change (the first event is the \
                current state; data is a `StateEvent`), `event: progress` when progress moves \
                (data is a `Progress`). The stream ends after a terminal state, or with `event: \
                deleted` if the study is deleted. A keep-alive comment comes every 5 s. One \
                client address may hold at most `--max-streams-per-client` streams (429 past \
                it).",
            "security": [{ "bearer": [] }, {}],
            "responses": {
                "200": {
                    "description": "An event stream.",
                    "content": { "text/event-stream": { "schema": { "type": "string" } } }
                },
                "401": { "$ref": "#/components/responses/Unauthorized" },
                "404": { "$ref": "#/components/responses/NotFound" },
                "429": { "$ref": "#/components/responses/TooManyStreams" },
                "503": { "$ref": "#/components/responses/Unavailable" }
            }
        }
    })
}

/// `/v1/events`
pub(super) fn v1_events() -> Value {
    json!({
        "get": {
            "tags": ["studies"],
            "operationId": "streamAllEvents",
            "summary": "One Server-Sent Events stream for every study",
            "description": "What a list of studies needs on one connection (a stream per study \
                would take a browser's six connections per host): first `event: hello`, then \
                `event: state` (data: a `StateEvent`) of every queued or running study; \
                afterwards `state` on every status change of any study — new ones included, \
                also those submitted to other nodes (the database is re-read every 2 s) —, \
                `progress` (data: `{id, done, total, status}`) and `deleted` (data: `{id}`). \
                The stream ends after 8 s without news; clients reconnect (and are told the \
                active studies again). Counts against `--max-streams-per-client`.",
            "security": [{ "bearer": [] }, {}],
            "responses": {
                "200": {
                    "description": "An event stream.",
                    "content": { "text/event-stream": { "schema": { "type": "string" } } }
                },
                "401": { "$ref": "#/components/responses/Unauthorized" },
                "429": { "$ref": "#/components/responses/TooManyStreams" },
                "503": { "$ref": "#/components/responses/Unavailable" }
            }
        }
    })
}

/// `/v1/studies/{id}/report`
pub(super) fn v1_studies_id_report() -> Value {
    json!({
        "parameters": [{ "$ref": "#/components/parameters/Id" }],
        "get": {
            "tags": ["studies"],
            "operationId": "getStudyReport",
            "summary": "A self-contained HTML report of the study",
            "description": "One HTML file with no external URL (inline SVG plots, inline style \
                sheet, no scripts): labels, criteria and numerics verdicts, key numbers, every \
                plot, the effective inputs (vehicle, track, solver, criteria with every default \
                spelled out), the spec as submitted, the rockstudy version and the date; print \
                CSS for PDF. Saved as `{name or kind}-{short id}.report.html`.",
            "security": [{ "bearer": [] }, {}],
            "responses": {
                "200": {
                    "description": "The report.",
                    "content": { "text/html": { "schema": { "type": "string" } } }
                },
                "401": { "$ref": "#/components/responses/Unauthorized" },
                "404": { "$ref": "#/components/responses/NotFound" },
                "503": { "$ref": "#/components/responses/Unavailable" }
            }
        }
    })
}

/// `/v1/studies/{id}/cancel`
pub(super) fn v1_studies_id_cancel() -> Value {
    json!({
        "parameters": [{ "$ref": "#/components/parameters/Id" }],
        "post": {
            "tags": ["studies"],
            "operationId": "cancelStudy",
            "summary": "Cancel a study",
            "description": "A queued study is cancelled at once; a running one stops within a \
                second (`cancel_requested` is true until it has). Cancelling a finished study \
                changes nothing.",
            "security": [{ "bearer": [] }, {}],
            "responses": {
                "202": {
                    "description": "The study after the request (without its spec).",
                    "content": {
                        "application/json": {
                            "schema": { "$ref": "#/components/schemas/Study" }
                        }
                    }
                },
                "401": { "$ref": "#/components/responses/Unauthorized" },
                "404": { "$ref": "#/components/responses/NotFound" },
                "503": { "$ref": "#/components/responses/Unavailable" }
            }
        }
    })
}

/// `/v1/studies/{id}/chunks`
pub(super) fn v1_studies_id_chunks() -> Value {
    json!({
        "parameters": [{ "$ref": "#/components/parameters/Id" }],
        "get": {
            "tags": ["cluster"],
            "operationId": "getStudyChunks",
            "summary": "How a study is split into chunks, and where and how often each ran",
            "description": "A coordinator plans each batch of a study's independent simulations \
                as chunks of about `--chunk-size` simulations; compute slots on any node claim \
                them under a lease. Steady-state sweeps (continuation), single runs and \
                stochastic analyses are one chunk holding the whole study. Chunk outputs are \
                dropped when the study ends (the result holds them); the rows stay.",
            "security": [{ "bearer": [] }, {}],
            "responses": {
                "200": {
                    "description": "The chunks in plan order (batch, index).",
                    "content": {
                        "application/json": {
                            "schema": { "$ref": "#/components/schemas/ChunkList" }
                        }
                    }
                },
                "401": { "$ref": "#/components/responses/Unauthorized" },
                "404": { "$ref": "#/components/responses/NotFound" },
                "503": { "$ref": "#/components/responses/Unavailable" }
            }
        }
    })
}

/// `/v1/studies/{id}/plots/{name}.svg`
pub(super) fn v1_studies_id_plots_name_svg() -> Value {
    json!({
        "parameters": [
            { "$ref": "#/components/parameters/Id" },
            {
                "name": "name",
                "in": "path",
                "required": true,
                "description": "A plot of the study, as listed in its `plots` field: \
                    `rock_angle`, `wheel_loads` (simulate: θc and the wheel loads vs time with \
                    their criteria, the settling time shaded, the first violation marked); \
                    `sweep`, `wheel_load` (+ `branches` for a \
                    steady-state sweep); `families`, `peak_change`, `morris` (sensitivity); \
                    `history`, `before_after` (optimize); `psd` or `rms_vs_speed` (stochastic); \
                    `psd_before_after`, `history` (stochastic_optimize); `psd_comparison` \
                    (monte_carlo); `response_curve` (periodic_response); `exceedance`, \
                    `fleet_quantiles` (fleet). Every SVG has a `<title>` naming the kind and \
                    study id.",
                "schema": { "type": "string" }
            }
        ],
        "get": {
            "tags": ["studies"],
            "operationId": "getStudyPlot",
            "summary": "A plot of the study's result as SVG, drawn server-side",
            "description": "Drawn once from the stored result (at most `--heavy-reads` results \
                decoded at a time) and kept in the read cache: a result never changes.",
            "security": [{ "bearer": [] }, {}],
            "responses": {
                "200": {
                    "description": "The plot.",
                    "content": { "image/svg+xml": { "schema": { "type": "string" } } }
                },
                "401": { "$ref": "#/components/responses/Unauthorized" },
                "404": {
                    "description": "No such study, or the study has no plot of that name \
                        (`plot-not-found`; the detail lists its plots).",
                    "content": {
                        "application/problem+json": {
                            "schema": { "$ref": "#/components/schemas/Problem" }
                        }
                    }
                },
                "409": {
                    "description": "The study has not succeeded (the detail names its status).",
                    "content": {
                        "application/problem+json": {
                            "schema": { "$ref": "#/components/schemas/Problem" }
                        }
                    }
                },
                "503": { "$ref": "#/components/responses/Unavailable" }
            }
        }
    })
}
