//! Operations comparing studies side by side.

use serde_json::{json, Value};

/// `/v1/compare`
pub(super) fn v1_compare() -> Value {
    json!({
        "get": {
            "tags": ["studies"],
            "operationId": "compareStudies",
            "summary": "Compare studies side by side",
            "description": "Per study its labels, effective inputs, key numbers, criteria and \
                numerics verdicts; every leaf of the effective specs that is not the same in \
                all of them (`differences`; arrays of more than 16 values compared whole); the \
                overlay plots they share (every study succeeded: all sweeps → `sweep`, \
                `roll_p2p`, `wheel_load`; all periodic responses → `response_curve`; all runs \
                → `rock_angle`).",
            "security": [{ "bearer": [] }, {}],
            "parameters": [{ "$ref": "#/components/parameters/Ids" }],
            "responses": {
                "200": {
                    "description": "The comparison.",
                    "content": {
                        "application/json": {
                            "schema": { "$ref": "#/components/schemas/Comparison" }
                        }
                    }
                },
                "400": { "$ref": "#/components/responses/BadRequest" },
                "401": { "$ref": "#/components/responses/Unauthorized" },
                "404": { "$ref": "#/components/responses/NotFound" },
                "503": { "$ref": "#/components/responses/Unavailable" }
            }
        }
    })
}

/// `/v1/compare/plots/{name}.svg`
pub(super) fn v1_compare_plots_name_svg() -> Value {
    json!({
        "parameters": [
            {
                "name": "name",
                "in": "path",
                "required": true,
                "description": "`sweep`, `roll_p2p`, `wheel_load` (sweeps: max |θc|, θc peak \
                    to peak with the roll criterion, minimum wheel load with the wheel-load \
                    criterion vs speed, both branches of steady-state ones), `response_curve` \
                    (periodic responses: stable solid, unstable dashed) or `rock_angle` (runs: \
                    θc vs time).",
                "schema": { "type": "string" }
            },
            { "$ref": "#/components/parameters/Ids" }
        ],
        "get": {
            "tags": ["studies"],
            "operationId": "getComparePlot",
            "summary": "An overlay plot of several studies, one series per study",
            "security": [{ "bearer": [] }, {}],
            "responses": {
                "200": {
                    "description": "The plot; its legend and `<title>` name each study (name \
                        and short id).",
                    "content": { "image/svg+xml": { "schema": { "type": "string" } } }
                },
                "400": { "$ref": "#/components/responses/BadRequest" },
                "401": { "$ref": "#/components/responses/Unauthorized" },
                "404": { "$ref": "#/components/responses/NotFound" },
                "409": {
                    "description": "A study has not succeeded (the detail names its status).",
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

/// `/v1/compare/report`
pub(super) fn v1_compare_report() -> Value {
    json!({
        "get": {
            "tags": ["studies"],
            "operationId": "getCompareReport",
            "summary": "A self-contained HTML report comparing studies",
            "description": "Like a study's report, for several: the key numbers and verdicts \
                side by side, the parameter differences, the overlay plots, then each study's \
                section.",
            "security": [{ "bearer": [] }, {}],
            "parameters": [{ "$ref": "#/components/parameters/Ids" }],
            "responses": {
                "200": {
                    "description": "The report.",
                    "content": { "text/html": { "schema": { "type": "string" } } }
                },
                "400": { "$ref": "#/components/responses/BadRequest" },
                "401": { "$ref": "#/components/responses/Unauthorized" },
                "404": { "$ref": "#/components/responses/NotFound" },
                "503": { "$ref": "#/components/responses/Unavailable" }
            }
        }
    })
}
