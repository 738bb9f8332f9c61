//! Operations of the service itself: nodes, vehicle presets, examples, the dashboard,
//! health, metrics and this document.

use serde_json::{json, Value};

/// `/v1/nodes`
pub(super) fn v1_nodes() -> Value {
    json!({
        "get": {
            "tags": ["cluster"],
            "operationId": "listNodes",
            "summary": "The nodes (API and worker processes) heard from in the last day",
            "description": "Every `rockstudy serve` and `rockstudy worker` process registers \
                itself and heartbeats. `state` is `alive` (heartbeat within one lease), `lost` \
                (silent for longer: its leased work is taken over by other nodes) or `stopped`.",
            "security": [{ "bearer": [] }, {}],
            "responses": {
                "200": {
                    "description": "Nodes, newest first, with the work each holds now.",
                    "content": {
                        "application/json": {
                            "schema": { "$ref": "#/components/schemas/NodeList" }
                        }
                    }
                },
                "401": { "$ref": "#/components/responses/Unauthorized" },
                "503": { "$ref": "#/components/responses/Unavailable" }
            }
        }
    })
}

/// `/v1/vehicles/default`
pub(super) fn v1_vehicles_default() -> Value {
    json!({
        "get": {
            "tags": ["reference"],
            "operationId": "getDefaultVehicle",
            "summary": "The default vehicle parameters (no token needed)",
            "responses": {
                "200": {
                    "description": "Vehicle parameters.",
                    "content": {
                        "application/json": {
                            "schema": { "$ref": "#/components/schemas/VehicleParams" }
                        }
                    }
                }
            }
        }
    })
}

/// `/v1/vehicles/{preset}`
pub(super) fn v1_vehicles_preset() -> Value {
    json!({
        "parameters": [
            {
                "name": "preset",
                "in": "path",
                "required": true,
                "schema": { "$ref": "#/components/schemas/VehiclePreset" }
            }
        ],
        "get": {
            "tags": ["reference"],
            "operationId": "getVehiclePreset",
            "summary": "The parameters of a vehicle preset (no token needed)",
            "responses": {
                "200": {
                    "description": "Vehicle parameters.",
                    "content": {
                        "application/json": {
                            "schema": { "$ref": "#/components/schemas/VehicleParams" }
                        }
                    }
                },
                "404": {
                    "description": "No such preset (`vehicle-preset-not-found`; the detail \
                        lists the presets).",
                    "content": {
                        "application/problem+json": {
                            "schema": { "$ref": "#/components/schemas/Problem" }
                        }
                    }
                }
            }
        }
    })
}

/// `/v1/examples`
pub(super) fn v1_examples() -> Value {
    json!({
        "get": {
            "tags": ["reference"],
            "operationId": "listExamples",
            "summary": "The example specs (no token needed)",
            "responses": {
                "200": {
                    "description": "Examples by name.",
                    "content": {
                        "application/json": {
                            "schema": {
                                "type": "object",
                                "required": ["items"],
                                "properties": {
                                    "items": {
                                        "type": "array",
                                        "items": {
                                            "type": "object",
                                            "required": ["name", "spec"],
                                            "properties": {
                                                "name": { "type": "string" },
                                                "spec": {
                                                    "$ref": "#/components/schemas/StudySpec"
                                                }
                                            }
                                        }
                                    }
                                }
                            }
                        }
                    }
                }
            }
        }
    })
}

/// `/`
pub(super) fn root() -> Value {
    json!({
        "get": {
            "tags": ["dashboard"],
            "operationId": "dashboard",
            "summary": "The design-review dashboard (HTML; assets embedded, see \
                docs/DASHBOARD.md)",
            "responses": {
                "200": {
                    "description": "The page.",
                    "headers": {
                        "Content-Security-Policy": {
                            "description": "Only the page's own script, style sheet, API calls \
                                and plot images; no inline code; `frame-ancestors 'none'`.",
                            "schema": { "type": "string" }
                        },
                        "X-Frame-Options": {
                            "description": "`DENY`: the page is never framed.",
                            "schema": { "type": "string" }
                        }
                    },
                    "content": { "text/html": { "schema": { "type": "string" } } }
                }
            }
        }
    })
}

/// `/dashboard/app.js`
pub(super) fn dashboard_app_js() -> Value {
    json!({
        "get": {
            "tags": ["dashboard"],
            "operationId": "dashboardScript",
            "summary": "The dashboard's script",
            "responses": {
                "200": {
                    "description": "JavaScript.",
                    "content": { "text/javascript": { "schema": { "type": "string" } } }
                }
            }
        }
    })
}

/// `/dashboard/style.css`
pub(super) fn dashboard_style_css() -> Value {
    json!({
        "get": {
            "tags": ["dashboard"],
            "operationId": "dashboardStyle",
            "summary": "The dashboard's style sheet",
            "responses": {
                "200": {
                    "description": "CSS.",
                    "content": { "text/css": { "schema": { "type": "string" } } }
                }
            }
        }
    })
}

/// `/healthz`
pub(super) fn healthz() -> Value {
    json!({
        "get": {
            "tags": ["operations"],
            "operationId": "healthz",
            "summary": "Liveness",
            "responses": {
                "200": {
                    "description": "The process is up.",
                    "content": {
                        "application/json": {
                            "schema": {
                                "type": "object",
                                "properties": { "status": { "type": "string", "const": "ok" } }
                            }
                        }
                    }
                }
            }
        }
    })
}

/// `/readyz`
pub(super) fn readyz() -> Value {
    json!({
        "get": {
            "tags": ["operations"],
            "operationId": "readyz",
            "summary": "Readiness (the database answers and takes this node's writes)",
            "description": "Writes this node's heartbeat and reads it back through another \
                connection, as every other node sees it.",
            "responses": {
                "200": {
                    "description": "Ready.",
                    "content": {
                        "application/json": {
                            "schema": {
                                "type": "object",
                                "properties": {
                                    "status": { "type": "string", "const": "ready" }
                                }
                            }
                        }
                    }
                },
                "503": {
                    "description": "Not ready (`not-ready`): the database does not answer, \
                        takes no writes (disk full, read-only, restarting), does not show this \
                        node's heartbeat (writes not committed: the node would show `lost`), or \
                        the node is shutting down.",
                    "headers": { "Retry-After": { "schema": { "type": "integer" } } },
                    "content": {
                        "application/problem+json": {
                            "schema": { "$ref": "#/components/schemas/Problem" }
                        }
                    }
                }
            }
        }
    })
}

/// `/metrics`
pub(super) fn metrics() -> Value {
    json!({
        "get": {
            "tags": ["operations"],
            "operationId": "metrics",
            "summary": "Prometheus metrics",
            "description": "`rockstudy_queue_depth`, `rockstudy_running`, `rockstudy_workers`, \
                `rockstudy_studies{status}` (in the database), \
                `rockstudy_studies_{succeeded,failed,cancelled}_total` (ended in this process), \
                `rockstudy_requeued_on_start_total`, `rockstudy_study_duration_seconds` \
                (histogram); the cluster: `rockstudy_nodes{state}` (alive, lost, stopped), \
                `rockstudy_cluster_slots` (compute slots of the alive nodes), \
                `rockstudy_chunks{status}` (in the database), \
                `rockstudy_chunk_runs_total{outcome}` (in this process); retention: \
                `rockstudy_retention_deleted_total{reason}` (age, bytes; in this process), \
                `rockstudy_stored_bytes` (at the last retention pass).",
            "responses": {
                "200": {
                    "description": "Text exposition format 0.0.4.",
                    "content": { "text/plain": { "schema": { "type": "string" } } }
                },
                "503": { "$ref": "#/components/responses/Unavailable" }
            }
        }
    })
}

/// `/openapi.json`
pub(super) fn openapi_json() -> Value {
    json!({
        "get": {
            "tags": ["operations"],
            "operationId": "openapi",
            "summary": "This document as JSON",
            "responses": {
                "200": {
                    "description": "OpenAPI 3.1 document.",
                    "content": { "application/json": { "schema": { "type": "object" } } }
                }
            }
        }
    })
}
