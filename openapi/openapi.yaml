openapi: 3.1.0
info:
  title: rockstudy batch-study service
  version: 0.1.0
  summary: Freight-car rocking simulations as durable batch jobs.
  description: |
    Submit a study spec (the same JSON `rockstudy run` takes), poll or stream its progress,
    and fetch the result as JSON or CSV. Studies are stored in SQLite (one server) or in a
    PostgreSQL database shared by any number of nodes, and survive restarts. Sweeps,
    sensitivity studies, Monte Carlo runs and optimizations are fanned out in chunks that
    any worker node runs (`GET /v1/studies/{id}/chunks`, `GET /v1/nodes`).

    Errors are RFC 9457 problem details (`application/problem+json`); validation failures
    list every offending field as `{field, message}` with the JSON path of the field.
    Malformed JSON syntax is 400; a body that is JSON but not a valid spec (wrong type,
    unknown field, unknown kind, out-of-range value) is 422.

    Browser clients (a dashboard) need their origin allowed with `--cors-origin`.

    Durability: a 202 from `POST /v1/studies` means the study is committed; from then on it
    is readable and reaches a terminal state. A storage fault (disk full, database
    read-only, locked, unreachable or restarting) is a 503 problem with `Retry-After` on
    any route, never a 202 and never a 500; nothing was changed, and the server recovers
    by itself once the fault is gone. 500 is left for defects and corrupt data. A method
    the route does not have is 405.

    Limits: a request head must arrive within `--header-timeout-s` of its first byte, a
    body within `--body-timeout-s` (408); idle connections close after `--keep-alive-s`;
    at most `--max-connections` are open (a busy server answers a new one 503) and
    `--max-streams-per-client` event streams per client address (429).

    When the server has a token, every `/v1` route except `GET /v1/vehicles/default`,
    `GET /v1/vehicles/{preset}` and `GET /v1/examples` needs `Authorization: Bearer <token>`.
  license:
    name: MIT
servers:
  - url: http://127.0.0.1:8080
security:
  - {}
  - bearer: []
tags:
  - name: studies
  - name: reference
  - name: operations
  - name: cluster
  - name: dashboard
paths:
  /v1/studies:
    post:
      tags: [studies]
      operationId: createStudy
      summary: Submit a study
      description: |
        Validates the spec fully, commits it to the queue, then answers 202: a 202 means the
        study is committed. A storage fault is 503 with `Retry-After` (nothing stored). With
        an `Idempotency-Key`, a retried POST with the same spec (compared by meaning: `15`
        and `15.0`, key order and spelled-out defaults do not matter) returns the same study
        (header `Idempotent-Replayed: true`); the same key with a spec of another meaning is
        422. Retry a 503 with the same key: on PostgreSQL a connection lost during the commit
        may have stored the study, and the key then finds it.

        Beside the spec the object may carry the study's labels, which are not part of the
        spec (they are taken out before it is parsed and stored apart; see `StudyLabels`):
        `name` (a string of at most 200 characters), `tags` (at most 20 strings of 1 to 40
        characters) and `notes` (at most 10 000 characters). A bad label is 422 naming the
        field and its range, with every spec error of the same body.
      security: [{ bearer: [] }, {}]
      parameters:
        - name: Idempotency-Key
          in: header
          required: false
          schema: { type: string, minLength: 1, maxLength: 255 }
      requestBody:
        required: true
        content:
          application/json:
            schema: { $ref: "#/components/schemas/StudySpec" }
            examples:
              simulate:
                value: { kind: simulate, model: mcm, speed_mph: 15, duration_s: 15 }
              sweep:
                value: { kind: sweep, model: mcm, speeds_mph: { from: 8, to: 25, step: 0.5 }, duration_s: 20 }
      responses:
        "202":
          description: Accepted and committed to the queue.
          headers:
            Location:
              description: URL of the study.
              schema: { type: string }
            Idempotent-Replayed:
              description: "`true` when an earlier submission with the same Idempotency-Key is returned."
              schema: { type: string }
          content:
            application/json:
              schema: { $ref: "#/components/schemas/Accepted" }
        "400": { $ref: "#/components/responses/BadRequest" }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "408": { $ref: "#/components/responses/RequestTimeout" }
        "413": { $ref: "#/components/responses/PayloadTooLarge" }
        "415": { $ref: "#/components/responses/UnsupportedMediaType" }
        "422": { $ref: "#/components/responses/InvalidSpec" }
        "429": { $ref: "#/components/responses/QueueFull" }
        "500": { $ref: "#/components/responses/Internal" }
        "503": { $ref: "#/components/responses/Unavailable" }
    get:
      tags: [studies]
      operationId: listStudies
      summary: List studies, newest first
      security: [{ bearer: [] }, {}]
      parameters:
        - { name: status, in: query, required: false, schema: { $ref: "#/components/schemas/Status" } }
        - { name: kind, in: query, required: false, schema: { $ref: "#/components/schemas/Kind" } }
        - { name: limit, in: query, required: false, schema: { type: integer, minimum: 1, maximum: 500, default: 50 } }
        - name: cursor
          in: query
          required: false
          description: The `next_cursor` of the previous page.
          schema: { type: string }
        - name: name
          in: query
          required: false
          description: Only studies whose name contains this text (ASCII case-insensitive).
          schema: { type: string, maxLength: 200 }
        - name: tag
          in: query
          required: false
          description: Only studies with this tag.
          schema: { type: string, maxLength: 40 }
      responses:
        "200":
          description: One page.
          content:
            application/json:
              schema: { $ref: "#/components/schemas/StudyPage" }
        "400": { $ref: "#/components/responses/BadRequest" }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "503": { $ref: "#/components/responses/Unavailable" }
  /v1/studies/{id}:
    parameters:
      - $ref: "#/components/parameters/Id"
    get:
      tags: [studies]
      operationId: getStudy
      summary: Status, progress, timestamps, attempts, error and spec of a study
      security: [{ bearer: [] }, {}]
      responses:
        "200":
          description: The study.
          content:
            application/json:
              schema: { $ref: "#/components/schemas/Study" }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "404": { $ref: "#/components/responses/NotFound" }
        "503": { $ref: "#/components/responses/Unavailable" }
    delete:
      tags: [studies]
      operationId: deleteStudy
      summary: Delete a study and its result (a running study is stopped first)
      security: [{ bearer: [] }, {}]
      responses:
        "204": { description: Deleted. }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "404": { $ref: "#/components/responses/NotFound" }
        "503": { $ref: "#/components/responses/Unavailable" }
    patch:
      tags: [studies]
      operationId: patchStudyLabels
      summary: Edit a study's name, tags and notes
      description: |
        A JSON merge-patch (RFC 7396) of the labels only: members `name`, `tags`, `notes`
        (`null` clears one; missing ones stay). Any other member is 422 naming it: the spec
        of a study never changes once submitted.
      security: [{ bearer: [] }, {}]
      requestBody:
        required: true
        content:
          application/merge-patch+json:
            schema: { $ref: "#/components/schemas/StudyLabels" }
          application/json:
            schema: { $ref: "#/components/schemas/StudyLabels" }
      responses:
        "200":
          description: The study after the change.
          content:
            application/json:
              schema: { $ref: "#/components/schemas/Study" }
        "400": { $ref: "#/components/responses/BadRequest" }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "404": { $ref: "#/components/responses/NotFound" }
        "415": { $ref: "#/components/responses/UnsupportedMediaType" }
        "422": { $ref: "#/components/responses/InvalidSpec" }
        "503": { $ref: "#/components/responses/Unavailable" }
  /v1/studies/{id}/result:
    parameters:
      - $ref: "#/components/parameters/Id"
    get:
      tags: [studies]
      operationId: getStudyResult
      summary: The result document (JSON), or its table as CSV
      description: |
        CSV with `?format=csv` or an `Accept` that prefers it (`text/csv`, `text/*`; q-values
        are weighed, JSON wins a tie, no `Accept` is JSON). Large results are sent in
        pieces and decoded at most `--heavy-reads` at a time (further reads wait their turn).
      security: [{ bearer: [] }, {}]
      parameters:
        - { name: format, in: query, required: false, schema: { type: string, enum: [json, csv] } }
      responses:
        "200":
          description: The result.
          content:
            application/json:
              schema: { $ref: "#/components/schemas/Result" }
            text/csv:
              schema: { type: string }
        "400": { $ref: "#/components/responses/BadRequest" }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "404": { $ref: "#/components/responses/NotFound" }
        "406":
          description: The result has no table (CSV asked), or neither JSON nor CSV is acceptable.
          content:
            application/problem+json:
              schema: { $ref: "#/components/schemas/Problem" }
        "409":
          description: The study has not succeeded (the detail names its status).
          content:
            application/problem+json:
              schema: { $ref: "#/components/schemas/Problem" }
        "503": { $ref: "#/components/responses/Unavailable" }
  /v1/studies/{id}/events:
    parameters:
      - $ref: "#/components/parameters/Id"
    get:
      tags: [studies]
      operationId: streamStudyEvents
      summary: Server-Sent Events of state changes and progress
      description: |
        `event: state` on every status change (the first event is the current state; data is
        a `StateEvent`), `event: progress` when progress moves (data is a `Progress`). The
        stream ends after a terminal state, or with `event: deleted` if the study is deleted.
        A keep-alive comment comes every 5 s. One client address may hold at most
        `--max-streams-per-client` streams (429 past it).
      security: [{ bearer: [] }, {}]
      responses:
        "200":
          description: An event stream.
          content:
            text/event-stream:
              schema: { type: string }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "404": { $ref: "#/components/responses/NotFound" }
        "429": { $ref: "#/components/responses/TooManyStreams" }
        "503": { $ref: "#/components/responses/Unavailable" }
  /v1/events:
    get:
      tags: [studies]
      operationId: streamAllEvents
      summary: One Server-Sent Events stream for every study
      description: |
        What a list of studies needs on one connection (a stream per study would take a
        browser's six connections per host): first `event: hello`, then `event: state`
        (data: a `StateEvent`) of every queued or running study; afterwards `state` on every
        status change of any study — new ones included, also those submitted to other
        nodes (the database is re-read every 2 s) —, `progress` (data: `{id, done, total,
        status}`) and `deleted` (data: `{id}`). The stream ends after 8 s without news;
        clients reconnect (and are told the active studies again). Counts against
        `--max-streams-per-client`.
      security: [{ bearer: [] }, {}]
      responses:
        "200":
          description: An event stream.
          content:
            text/event-stream:
              schema: { type: string }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "429": { $ref: "#/components/responses/TooManyStreams" }
        "503": { $ref: "#/components/responses/Unavailable" }
  /v1/studies/{id}/report:
    parameters:
      - $ref: "#/components/parameters/Id"
    get:
      tags: [studies]
      operationId: getStudyReport
      summary: A self-contained HTML report of the study
      description: |
        One HTML file with no external URL (inline SVG plots, inline style sheet, no
        scripts): labels, criteria and numerics verdicts, key numbers, every plot, the
        effective inputs (vehicle, track, solver, criteria with every default spelled out),
        the spec as submitted, the rockstudy version and the date; print CSS for PDF.
        Saved as `{name or kind}-{short id}.report.html`.
      security: [{ bearer: [] }, {}]
      responses:
        "200":
          description: The report.
          content:
            text/html:
              schema: { type: string }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "404": { $ref: "#/components/responses/NotFound" }
        "503": { $ref: "#/components/responses/Unavailable" }
  /v1/compare:
    get:
      tags: [studies]
      operationId: compareStudies
      summary: Compare studies side by side
      description: |
        Per study its labels, effective inputs, key numbers, criteria and numerics
        verdicts; every leaf of the effective specs that is not the same in all of them
        (`differences`; arrays of more than 16 values compared whole); the overlay plots
        they share (every study succeeded: all sweeps → `sweep`, all runs → `rock_angle`).
      security: [{ bearer: [] }, {}]
      parameters:
        - $ref: "#/components/parameters/Ids"
      responses:
        "200":
          description: The comparison.
          content:
            application/json:
              schema: { $ref: "#/components/schemas/Comparison" }
        "400": { $ref: "#/components/responses/BadRequest" }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "404": { $ref: "#/components/responses/NotFound" }
        "503": { $ref: "#/components/responses/Unavailable" }
  /v1/compare/plots/{name}.svg:
    parameters:
      - name: name
        in: path
        required: true
        description: "`sweep` (sweeps: peak rock angle vs speed, both branches of steady-state ones) or `rock_angle` (runs: θc vs time)."
        schema: { type: string }
      - $ref: "#/components/parameters/Ids"
    get:
      tags: [studies]
      operationId: getComparePlot
      summary: An overlay plot of several studies, one series per study
      security: [{ bearer: [] }, {}]
      responses:
        "200":
          description: The plot; its legend and `<title>` name each study (name and short id).
          content:
            image/svg+xml:
              schema: { type: string }
        "400": { $ref: "#/components/responses/BadRequest" }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "404": { $ref: "#/components/responses/NotFound" }
        "409":
          description: A study has not succeeded (the detail names its status).
          content:
            application/problem+json:
              schema: { $ref: "#/components/schemas/Problem" }
        "503": { $ref: "#/components/responses/Unavailable" }
  /v1/compare/report:
    get:
      tags: [studies]
      operationId: getCompareReport
      summary: A self-contained HTML report comparing studies
      description: |
        Like a study's report, for several: the key numbers and verdicts side by side,
        the parameter differences, the overlay plots, then each study's section.
      security: [{ bearer: [] }, {}]
      parameters:
        - $ref: "#/components/parameters/Ids"
      responses:
        "200":
          description: The report.
          content:
            text/html:
              schema: { type: string }
        "400": { $ref: "#/components/responses/BadRequest" }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "404": { $ref: "#/components/responses/NotFound" }
        "503": { $ref: "#/components/responses/Unavailable" }
  /v1/studies/{id}/cancel:
    parameters:
      - $ref: "#/components/parameters/Id"
    post:
      tags: [studies]
      operationId: cancelStudy
      summary: Cancel a study
      description: |
        A queued study is cancelled at once; a running one stops within a second
        (`cancel_requested` is true until it has). Cancelling a finished study changes nothing.
      security: [{ bearer: [] }, {}]
      responses:
        "202":
          description: The study after the request (without its spec).
          content:
            application/json:
              schema: { $ref: "#/components/schemas/Study" }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "404": { $ref: "#/components/responses/NotFound" }
        "503": { $ref: "#/components/responses/Unavailable" }
  /v1/studies/{id}/chunks:
    parameters:
      - $ref: "#/components/parameters/Id"
    get:
      tags: [cluster]
      operationId: getStudyChunks
      summary: How a study is split into chunks, and where and how often each ran
      description: |
        A coordinator plans each batch of a study's independent simulations as chunks of
        about `--chunk-size` simulations; compute slots on any node claim them under a
        lease. Steady-state sweeps (continuation), single runs and stochastic analyses are
        one chunk holding the whole study. Chunk outputs are dropped when the study ends
        (the result holds them); the rows stay.
      security: [{ bearer: [] }, {}]
      responses:
        "200":
          description: The chunks in plan order (batch, index).
          content:
            application/json:
              schema: { $ref: "#/components/schemas/ChunkList" }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "404": { $ref: "#/components/responses/NotFound" }
        "503": { $ref: "#/components/responses/Unavailable" }
  /v1/nodes:
    get:
      tags: [cluster]
      operationId: listNodes
      summary: The nodes (API and worker processes) heard from in the last day
      description: |
        Every `rockstudy serve` and `rockstudy worker` process registers itself and
        heartbeats. `state` is `alive` (heartbeat within one lease), `lost` (silent for
        longer: its leased work is taken over by other nodes) or `stopped`.
      security: [{ bearer: [] }, {}]
      responses:
        "200":
          description: Nodes, newest first, with the work each holds now.
          content:
            application/json:
              schema: { $ref: "#/components/schemas/NodeList" }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "503": { $ref: "#/components/responses/Unavailable" }
  /v1/studies/{id}/plots/{name}.svg:
    parameters:
      - $ref: "#/components/parameters/Id"
      - name: name
        in: path
        required: true
        description: |
          A plot of the study, as listed in its `plots` field: `rock_angle` (simulate);
          `sweep`, `wheel_load` (+ `branches` for a steady-state sweep); `families`,
          `peak_change`, `morris` (sensitivity); `history`, `before_after` (optimize);
          `psd` or `rms_vs_speed` (stochastic); `psd_before_after`, `history`
          (stochastic_optimize); `psd_comparison` (monte_carlo); `response_curve`
          (periodic_response); `exceedance`, `fleet_quantiles` (fleet). Every SVG has a
          `<title>` naming the kind and study id.
        schema: { type: string }
    get:
      tags: [studies]
      operationId: getStudyPlot
      summary: A plot of the study's result as SVG, drawn server-side
      description: |
        Drawn once from the stored result (at most `--heavy-reads` results decoded at a
        time) and kept in the read cache: a result never changes.
      security: [{ bearer: [] }, {}]
      responses:
        "200":
          description: The plot.
          content:
            image/svg+xml:
              schema: { type: string }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "404":
          description: No such study, or the study has no plot of that name (`plot-not-found`; the detail lists its plots).
          content:
            application/problem+json:
              schema: { $ref: "#/components/schemas/Problem" }
        "409":
          description: The study has not succeeded (the detail names its status).
          content:
            application/problem+json:
              schema: { $ref: "#/components/schemas/Problem" }
        "503": { $ref: "#/components/responses/Unavailable" }
  /v1/vehicles/default:
    get:
      tags: [reference]
      operationId: getDefaultVehicle
      summary: The default vehicle parameters (no token needed)
      responses:
        "200":
          description: Vehicle parameters.
          content:
            application/json:
              schema: { $ref: "#/components/schemas/VehicleParams" }
  /v1/vehicles/{preset}:
    parameters:
      - name: preset
        in: path
        required: true
        schema: { $ref: "#/components/schemas/VehiclePreset" }
    get:
      tags: [reference]
      operationId: getVehiclePreset
      summary: The parameters of a vehicle preset (no token needed)
      responses:
        "200":
          description: Vehicle parameters.
          content:
            application/json:
              schema: { $ref: "#/components/schemas/VehicleParams" }
        "404":
          description: No such preset (`vehicle-preset-not-found`; the detail lists the presets).
          content:
            application/problem+json:
              schema: { $ref: "#/components/schemas/Problem" }
  /v1/examples:
    get:
      tags: [reference]
      operationId: listExamples
      summary: The example specs (no token needed)
      responses:
        "200":
          description: Examples by name.
          content:
            application/json:
              schema:
                type: object
                required: [items]
                properties:
                  items:
                    type: array
                    items:
                      type: object
                      required: [name, spec]
                      properties:
                        name: { type: string }
                        spec: { $ref: "#/components/schemas/StudySpec" }
  /:
    get:
      tags: [dashboard]
      operationId: dashboard
      summary: The design-review dashboard (HTML; assets embedded, see docs/DASHBOARD.md)
      responses:
        "200":
          description: The page.
          headers:
            Content-Security-Policy:
              description: Only the page's own script, style sheet, API calls and plot images; no inline code; `frame-ancestors 'none'`.
              schema: { type: string }
            X-Frame-Options:
              description: "`DENY`: the page is never framed."
              schema: { type: string }
          content:
            text/html:
              schema: { type: string }
  /dashboard/app.js:
    get:
      tags: [dashboard]
      operationId: dashboardScript
      summary: The dashboard's script
      responses:
        "200":
          description: JavaScript.
          content:
            text/javascript:
              schema: { type: string }
  /dashboard/style.css:
    get:
      tags: [dashboard]
      operationId: dashboardStyle
      summary: The dashboard's style sheet
      responses:
        "200":
          description: CSS.
          content:
            text/css:
              schema: { type: string }
  /healthz:
    get:
      tags: [operations]
      operationId: healthz
      summary: Liveness
      responses:
        "200":
          description: The process is up.
          content:
            application/json:
              schema: { type: object, properties: { status: { type: string, const: ok } } }
  /readyz:
    get:
      tags: [operations]
      operationId: readyz
      summary: Readiness (the database answers and takes this node's writes)
      description: |
        Writes this node's heartbeat and reads it back through another connection, as
        every other node sees it.
      responses:
        "200":
          description: Ready.
          content:
            application/json:
              schema: { type: object, properties: { status: { type: string, const: ready } } }
        "503":
          description: |
            Not ready (`not-ready`): the database does not answer, takes no writes (disk
            full, read-only, restarting), does not show this node's heartbeat (writes not
            committed: the node would show `lost`), or the node is shutting down.
          headers:
            Retry-After:
              schema: { type: integer }
          content:
            application/problem+json:
              schema: { $ref: "#/components/schemas/Problem" }
  /metrics:
    get:
      tags: [operations]
      operationId: metrics
      summary: Prometheus metrics
      description: |
        `rockstudy_queue_depth`, `rockstudy_running`, `rockstudy_workers`,
        `rockstudy_studies{status}` (in the database), `rockstudy_studies_{succeeded,failed,cancelled}_total`
        (ended in this process), `rockstudy_requeued_on_start_total`,
        `rockstudy_study_duration_seconds` (histogram); the cluster: `rockstudy_nodes{state}`
        (alive, lost, stopped), `rockstudy_cluster_slots` (compute slots of the alive nodes),
        `rockstudy_chunks{status}` (in the database), `rockstudy_chunk_runs_total{outcome}`
        (in this process); retention: `rockstudy_retention_deleted_total{reason}` (age,
        bytes; in this process), `rockstudy_stored_bytes` (at the last retention pass).
      responses:
        "200":
          description: Text exposition format 0.0.4.
          content:
            text/plain:
              schema: { type: string }
        "503": { $ref: "#/components/responses/Unavailable" }
  /openapi.json:
    get:
      tags: [operations]
      operationId: openapi
      summary: This document as JSON
      responses:
        "200":
          description: OpenAPI 3.1 document.
          content:
            application/json:
              schema: { type: object }
components:
  securitySchemes:
    bearer:
      type: http
      scheme: bearer
  parameters:
    Id:
      name: id
      in: path
      required: true
      description: |
        Study id (UUID), or a unique prefix of one of at least 8 characters (the short ids
        the dashboard shows; any case). No match is 404, a prefix of several ids 409
        (`ambiguous-id`).
      schema: { type: string }
    Ids:
      name: ids
      in: query
      required: true
      description: 2 to 8 study ids (or unique prefixes of at least 8 characters), comma-separated.
      schema: { type: string }
  responses:
    BadRequest:
      description: Malformed JSON syntax, or an invalid query parameter (`bad-query`) or header (`bad-header`, e.g. `Idempotency-Key`); `errors` names it.
      content:
        application/problem+json:
          schema: { $ref: "#/components/schemas/Problem" }
    Unauthorized:
      description: "A token is configured and the request has no valid `Authorization: Bearer` header."
      headers:
        WWW-Authenticate:
          schema: { type: string }
      content:
        application/problem+json:
          schema: { $ref: "#/components/schemas/Problem" }
    NotFound:
      description: No study with this id.
      content:
        application/problem+json:
          schema: { $ref: "#/components/schemas/Problem" }
    PayloadTooLarge:
      description: The body is larger than the configured limit (`--body-limit-bytes`).
      content:
        application/problem+json:
          schema: { $ref: "#/components/schemas/Problem" }
    UnsupportedMediaType:
      description: The content type is not `application/json` (or `application/*+json`).
      content:
        application/problem+json:
          schema: { $ref: "#/components/schemas/Problem" }
    InvalidSpec:
      description: |
        The body is JSON but not a valid spec: wrong shape or type, unknown field or kind,
        out-of-range or inconsistent values, or more simulations than the service allows
        (`--max-simulations`). `errors` names every offending field.
      content:
        application/problem+json:
          schema: { $ref: "#/components/schemas/Problem" }
    QueueFull:
      description: The queue holds `--queue-limit` studies; retry after `Retry-After` seconds.
      headers:
        Retry-After:
          schema: { type: integer }
      content:
        application/problem+json:
          schema: { $ref: "#/components/schemas/Problem" }
    Internal:
      description: A defect or corrupt data (never a storage fault); the server log names the cause.
      content:
        application/problem+json:
          schema: { $ref: "#/components/schemas/Problem" }
    RequestTimeout:
      description: The request body did not arrive within `--body-timeout-s`.
      content:
        application/problem+json:
          schema: { $ref: "#/components/schemas/Problem" }
    Unavailable:
      description: |
        The database cannot serve the request now (`unavailable`: disk full, read-only,
        I/O error, locked, unreachable or restarting), or every connection of the server
        is busy; nothing was changed. Retry after `Retry-After` seconds.
      headers:
        Retry-After:
          schema: { type: integer }
      content:
        application/problem+json:
          schema: { $ref: "#/components/schemas/Problem" }
    TooManyStreams:
      description: This client address holds `--max-streams-per-client` event streams (`too-many-streams`); retry after `Retry-After` seconds.
      headers:
        Retry-After:
          schema: { type: integer }
      content:
        application/problem+json:
          schema: { $ref: "#/components/schemas/Problem" }
  schemas:
    Problem:
      type: object
      description: RFC 9457 problem details.
      required: [type, title, status, detail]
      properties:
        type: { type: string, format: uri }
        title: { type: string }
        status: { type: integer }
        detail: { type: string }
        errors:
          type: array
          items: { $ref: "#/components/schemas/FieldError" }
        study_status:
          $ref: "#/components/schemas/Status"
          description: In 409 answers of the result route, the study's status.
    FieldError:
      type: object
      required: [field, message]
      properties:
        field: { type: string, description: "JSON path of the field (`vehicle.m_c`, `speeds_mph.step`); empty for the whole body." }
        message: { type: string }
    Status:
      type: string
      enum: [queued, running, succeeded, failed, cancelled]
    Kind:
      type: string
      enum: [simulate, sweep, sensitivity, optimize, stochastic, stochastic_optimize, monte_carlo, periodic_response, fleet, sobol]
    Progress:
      type: object
      required: [done, total]
      properties:
        done: { type: integer, minimum: 0 }
        total: { type: integer, minimum: 0 }
    Links:
      type: object
      required: [self, result, events, cancel, chunks]
      properties:
        self: { type: string }
        result: { type: string }
        events: { type: string }
        cancel: { type: string }
        chunks: { type: string }
    Accepted:
      type: object
      required: [id, status, links]
      properties:
        id: { type: string, format: uuid }
        status: { $ref: "#/components/schemas/Status" }
        links: { $ref: "#/components/schemas/Links" }
    Study:
      type: object
      required: [id, kind, status, progress, attempts, error, cancel_requested, created_at, started_at, finished_at, node, links]
      properties:
        id: { type: string, format: uuid }
        kind: { $ref: "#/components/schemas/Kind" }
        status: { $ref: "#/components/schemas/Status" }
        progress: { $ref: "#/components/schemas/Progress" }
        attempts: { type: integer, description: Runs started (reruns after a crash count). }
        error: { type: [string, "null"], description: "Why the study failed (`time limit: ...`, numerical failure, gave up after N attempts...)." }
        cancel_requested: { type: boolean }
        created_at: { type: string, format: date-time }
        started_at: { type: [string, "null"], format: date-time }
        finished_at: { type: [string, "null"], format: date-time }
        node: { type: [string, "null"], description: "Id of the node coordinating the study (the last one once it has ended); see GET /v1/nodes." }
        spec: { $ref: "#/components/schemas/StudySpec", description: "The spec as submitted (single study only)." }
        links: { $ref: "#/components/schemas/Links" }
        plots:
          type: array
          description: "The study's SVG plots (single study only; listed from the spec, served once it has succeeded)."
          items: { $ref: "#/components/schemas/PlotLink" }
        name: { type: [string, "null"], maxLength: 200 }
        tags: { type: array, maxItems: 20, items: { type: string, minLength: 1, maxLength: 40 } }
        notes: { type: [string, "null"], maxLength: 10000 }
        downloads:
          type: object
          description: "Which downloads the study offers, decided from its spec (single study only): `csv` only when the kind has a table."
          required: [json, csv, report]
          properties:
            json: { type: boolean }
            csv: { type: boolean }
            report: { type: boolean }
    StudyLabels:
      type: object
      additionalProperties: false
      properties:
        name: { type: [string, "null"], maxLength: 200 }
        tags:
          type: [array, "null"]
          maxItems: 20
          items: { type: string, minLength: 1, maxLength: 40 }
        notes: { type: [string, "null"], maxLength: 10000 }
    Verdict:
      type: object
      required: [ok, detail]
      properties:
        ok: { type: [boolean, "null"], description: "Pass / converged; null when the result does not say." }
        detail: { type: string }
    StudySummary:
      type: object
      required: [id, name, tags, kind, status, created_at, inputs, key_numbers, criteria, numerics]
      properties:
        id: { type: string, format: uuid }
        name: { type: [string, "null"] }
        tags: { type: array, items: { type: string } }
        notes: { type: [string, "null"] }
        kind: { $ref: "#/components/schemas/Kind" }
        status: { $ref: "#/components/schemas/Status" }
        created_at: { type: string, format: date-time }
        inputs: { type: object, description: "The effective spec: every default spelled out (vehicle, track, solver, criteria, …)." }
        key_numbers:
          type: array
          items:
            type: object
            required: [label, value]
            properties:
              label: { type: string, description: "With its unit, e.g. `peak max |θc| [deg]`." }
              value: {}
        criteria: { $ref: "#/components/schemas/Verdict" }
        numerics: { $ref: "#/components/schemas/Verdict" }
    Comparison:
      type: object
      required: [ids, studies, differences, plots, links]
      properties:
        ids: { type: array, items: { type: string, format: uuid } }
        studies: { type: array, items: { $ref: "#/components/schemas/StudySummary" } }
        differences:
          type: array
          items:
            type: object
            required: [path, values]
            properties:
              path: { type: string, examples: [vehicle.c_t] }
              values: { type: array, description: One value per study (null where it has none). }
        plots: { type: array, items: { $ref: "#/components/schemas/PlotLink" } }
        links:
          type: object
          required: [self, report]
          properties:
            self: { type: string }
            report: { type: string }
    Chunk:
      type: object
      required: [batch, index, status, simulations, done, attempts, node, error, created_at, started_at, finished_at, lease_expires_at]
      properties:
        batch: { type: integer, minimum: 0, description: "Batch of the study's driver (an optimization has one per iteration)." }
        index: { type: integer, minimum: 0 }
        status: { type: string, enum: [queued, running, done, failed, cancelled] }
        simulations: { type: integer, minimum: 0 }
        done: { type: integer, minimum: 0, description: Simulations finished in the current run. }
        attempts: { type: integer, minimum: 0, description: "Runs started; more than 1 after a node died holding the chunk." }
        node: { type: [string, "null"], description: Id of the node that ran (or runs) the chunk. }
        error: { type: [string, "null"] }
        created_at: { type: string, format: date-time }
        started_at: { type: [string, "null"], format: date-time }
        finished_at: { type: [string, "null"], format: date-time }
        lease_expires_at: { type: [string, "null"], format: date-time }
    ChunkList:
      type: object
      required: [study, chunks]
      properties:
        study: { type: string, format: uuid }
        chunks:
          type: array
          items: { $ref: "#/components/schemas/Chunk" }
    Node:
      type: object
      required: [id, name, host, pid, role, slots, version, started_at, stopped_at, state, last_heartbeat, studies, chunks]
      properties:
        id: { type: string, format: uuid }
        name: { type: string, description: "--node-name, or host:pid." }
        host: { type: string }
        pid: { type: integer }
        role: { type: string, enum: [api, worker, api+worker] }
        slots: { type: integer, minimum: 0, description: Compute slots (chunks run at the same time). }
        version: { type: string }
        started_at: { type: string, format: date-time }
        stopped_at: { type: [string, "null"], format: date-time }
        state: { type: string, enum: [alive, lost, stopped] }
        last_heartbeat: { type: string, format: date-time }
        studies:
          type: array
          description: Ids of the studies the node coordinates now.
          items: { type: string }
        chunks:
          type: array
          description: "Chunks the node runs now, as `study/batch/index`."
          items: { type: string }
    NodeList:
      type: object
      required: [nodes]
      properties:
        nodes:
          type: array
          items: { $ref: "#/components/schemas/Node" }
    PlotLink:
      type: object
      required: [name, title, url]
      properties:
        name: { type: string, examples: [sweep] }
        title: { type: string }
        url: { type: string, examples: ["/v1/studies/3f0c.../plots/sweep.svg"] }
    StudyPage:
      type: object
      required: [items, next_cursor]
      properties:
        items:
          type: array
          items: { $ref: "#/components/schemas/Study" }
        next_cursor: { type: [string, "null"] }
    StateEvent:
      type: object
      required: [id, status, progress, attempts]
      properties:
        id: { type: string }
        status: { $ref: "#/components/schemas/Status" }
        progress: { $ref: "#/components/schemas/Progress" }
        attempts: { type: integer }
        error: { type: [string, "null"] }
    Result:
      type: object
      description: The study's result document; `kind` tells which study produced it. Every result echoes its effective `inputs` (the spec with its preset merged and every default filled, which runs again to the same result) and may carry `warnings` (an optimum on a bound of the design space, a linearization outside its range). Sweeps list `violations` of the criteria.
      required: [kind, inputs]
      properties:
        kind: { $ref: "#/components/schemas/Kind" }
        inputs: { $ref: "#/components/schemas/StudySpec" }
        warnings: { type: array, items: { type: string } }
      additionalProperties: true
    StudySpec:
      description: A study, tagged by `kind`.
      oneOf:
        - $ref: "#/components/schemas/SimulateSpec"
        - $ref: "#/components/schemas/SweepSpec"
        - $ref: "#/components/schemas/SensitivitySpec"
        - $ref: "#/components/schemas/OptimizeSpec"
        - $ref: "#/components/schemas/StochasticSpec"
        - $ref: "#/components/schemas/StochasticOptimizeSpec"
        - $ref: "#/components/schemas/MonteCarloSpec"
        - $ref: "#/components/schemas/PeriodicResponseSpec"
        - $ref: "#/components/schemas/FleetSpec"
        - $ref: "#/components/schemas/SobolSpec"
      discriminator:
        propertyName: kind
        mapping:
          simulate: "#/components/schemas/SimulateSpec"
          sweep: "#/components/schemas/SweepSpec"
          sensitivity: "#/components/schemas/SensitivitySpec"
          optimize: "#/components/schemas/OptimizeSpec"
          stochastic: "#/components/schemas/StochasticSpec"
          stochastic_optimize: "#/components/schemas/StochasticOptimizeSpec"
          monte_carlo: "#/components/schemas/MonteCarloSpec"
          periodic_response: "#/components/schemas/PeriodicResponseSpec"
          fleet: "#/components/schemas/FleetSpec"
          sobol: "#/components/schemas/SobolSpec"
    ModelKind:
      type: string
      enum: [mcm, scm]
      default: mcm
      description: mcm = multiconfiguration model (ch. 4); scm = single configuration model (ch. 5).
    InitialCondition:
      description: "Start state (default static_equilibrium for both models, docs/MODEL.md §6): static_equilibrium = equilibrium on the rails as they are at t = 0, moving with them; level_equilibrium = equilibrium on level track at rest (the run begins with the rail step at t = 0); unloaded = every spring unstrained, released under gravity (the seed's App. II start); or an explicit state."
      oneOf:
        - type: "null"
        - type: string
          enum: [static_equilibrium, level_equilibrium, unloaded]
        - type: object
          additionalProperties: false
          required: [x]
          properties:
            x: { type: array, items: { type: number }, description: "Coordinates: MCM [Z_c, Y_c, θ_c, Z_t, Y_t, θ_t] (6), SCM [Z_c, Y_c, θ_c, Z_t, Y_t, θ_t, Z_w, Y_w, θ_w] (9) [in, rad]." }
            v: { type: array, items: { type: number }, description: "Velocities, same order; zero if absent." }
            configuration: { type: [string, "null"], enum: ["1", "2a", "2b", "3a", "3b", "4a", "4b", null], description: "MCM only; default 1." }
    SimulateSpec:
      type: object
      additionalProperties: false
      required: [kind, speed_mph]
      properties:
        kind: { type: string, const: simulate }
        model: { $ref: "#/components/schemas/ModelKind" }
        speed_mph: { type: number, minimum: 0.5, maximum: 150 }
        duration_s: { type: number, minimum: 0.01, maximum: 600, default: 15 }
        vehicle: { $ref: "#/components/schemas/VehicleParams" }
        vehicle_preset: { $ref: "#/components/schemas/VehiclePreset" }
        track: { $ref: "#/components/schemas/TrackSpec" }
        solver: { $ref: "#/components/schemas/SolverSpec" }
        criteria: { $ref: "#/components/schemas/CriteriaSpec" }
        initial: { $ref: "#/components/schemas/InitialCondition" }
        time_series: { type: boolean, default: true }
    SweepSpec:
      type: object
      additionalProperties: false
      required: [kind]
      properties:
        kind: { type: string, const: sweep }
        model: { $ref: "#/components/schemas/ModelKind" }
        mode: { type: string, enum: [transient, steady_state], default: transient }
        speeds_mph: { $ref: "#/components/schemas/SpeedRange" }
        duration_s: { type: number, minimum: 0.01, maximum: 600, default: 15 }
        vehicle: { $ref: "#/components/schemas/VehicleParams" }
        vehicle_preset: { $ref: "#/components/schemas/VehiclePreset" }
        track: { $ref: "#/components/schemas/TrackSpec" }
        solver: { $ref: "#/components/schemas/SolverSpec" }
        criteria: { $ref: "#/components/schemas/CriteriaSpec" }
        steady: { $ref: "#/components/schemas/SteadyOptions" }
        initial: { $ref: "#/components/schemas/InitialCondition" }
    SensitivitySpec:
      type: object
      additionalProperties: false
      required: [kind]
      description: One-at-a-time `parameters` and/or a Morris screening; at least one of them.
      properties:
        kind: { type: string, const: sensitivity }
        model: { $ref: "#/components/schemas/ModelKind" }
        speeds_mph: { $ref: "#/components/schemas/SpeedRange" }
        duration_s: { type: number, minimum: 0.01, maximum: 600, default: 15 }
        vehicle: { $ref: "#/components/schemas/VehicleParams" }
        vehicle_preset: { $ref: "#/components/schemas/VehiclePreset" }
        track: { $ref: "#/components/schemas/TrackSpec" }
        solver: { $ref: "#/components/schemas/SolverSpec" }
        criteria: { $ref: "#/components/schemas/CriteriaSpec" }
        initial: { $ref: "#/components/schemas/InitialCondition" }
        parameters:
          type: object
          description: Parameter name (vehicle or track) → 1 to 100 values to try.
          additionalProperties:
            type: array
            minItems: 1
            maxItems: 100
            items: { type: number }
        morris: { oneOf: [{ $ref: "#/components/schemas/MorrisSpec" }, { type: "null" }] }
    MorrisSpec:
      type: object
      additionalProperties: false
      required: [ranges]
      properties:
        ranges:
          type: object
          additionalProperties: { $ref: "#/components/schemas/Bounds" }
        trajectories: { type: integer, minimum: 1, maximum: 1000, default: 10 }
        levels: { type: integer, minimum: 2, maximum: 20, default: 4, description: even }
        seed: { type: integer, minimum: 0, default: 0 }
    Bounds:
      type: array
      description: "[lo, hi] with lo < hi."
      minItems: 2
      maxItems: 2
      items: { type: number }
    OptimizeSpec:
      type: object
      additionalProperties: false
      required: [kind]
      description: Minimax design; give `design` bounds or a `preset` (or both).
      properties:
        kind: { type: string, const: optimize }
        model: { $ref: "#/components/schemas/ModelKind" }
        speeds_mph: { $ref: "#/components/schemas/SpeedRange" }
        duration_s: { type: number, minimum: 0.01, maximum: 600, default: 15 }
        vehicle: { $ref: "#/components/schemas/VehicleParams" }
        vehicle_preset: { $ref: "#/components/schemas/VehiclePreset" }
        track: { $ref: "#/components/schemas/TrackSpec" }
        solver: { $ref: "#/components/schemas/SolverSpec" }
        criteria: { $ref: "#/components/schemas/CriteriaSpec" }
        initial: { $ref: "#/components/schemas/InitialCondition" }
        design:
          type: object
          additionalProperties: { $ref: "#/components/schemas/Bounds" }
        preset: { type: [string, "null"], enum: [group1, group1_soft, group1_hard, group2, group3, null] }
        objective:
          type: string
          enum: [max_abs_rock_angle, peak_to_peak_rock_angle, min_wheel_load, max_side_bearing_force, fleet_exceedance]
          default: max_abs_rock_angle
          description: "fleet_exceedance: the largest over the speeds of the fraction of a fleet around each candidate (`uncertain`, `fleet`) that exceeds the criterion (docs/MODEL.md §14)."
        uncertain:
          type: object
          maxProperties: 40
          description: "objective fleet_exceedance only: each parameter's spread about the candidate's value (a design variable's distribution moves with it)."
          additionalProperties: { $ref: "#/components/schemas/Distribution" }
        fleet:
          type: object
          additionalProperties: false
          description: "objective fleet_exceedance only: the cars of every candidate's fleet (the same points of the unit cube for every candidate: common random numbers)."
          properties:
            samples: { type: integer, minimum: 2, maximum: 5000, default: 64 }
            sampling: { $ref: "#/components/schemas/Sampling" }
            seed: { type: integer, minimum: 0, default: 1 }
            criterion: { $ref: "#/components/schemas/ExceedanceCriterion" }
            correlations: { $ref: "#/components/schemas/Correlations" }
        constraints:
          type: array
          items: { $ref: "#/components/schemas/Constraint" }
        method: { type: string, enum: [pattern_search, rotating_coordinates, nelder_mead], default: pattern_search }
        starts: { type: integer, minimum: 1, maximum: 100, default: 1 }
        seed: { type: integer, minimum: 0, default: 0 }
        max_evaluations: { type: integer, minimum: 1, maximum: 10000, default: 150 }
        initial_step: { type: number, minimum: 0.0001, maximum: 1, default: 0.125 }
        tolerance: { type: number, minimum: 0.000001, maximum: 1, default: 0.01 }
    TrackPsdSpec:
      type: object
      additionalProperties: false
      description: Track irregularity PSD, eq. 3.7, with App. VIII's constants A = a·V, Ω_C = ω_c·V, Ω_S = ω_s·V (V in mph).
      properties:
        h: { type: number, minimum: 0.001, maximum: 10, default: 0.05, description: "1 = random only; small = strong periodic peak" }
        a_per_mph: { type: number, minimum: 0, maximum: 1, default: 0.0015 }
        omega_c_per_mph: { type: number, minimum: 0.001, maximum: 10, default: 0.2513 }
        omega_s_per_mph: { type: number, minimum: 0.001, maximum: 10, default: 0.134 }
    FrequencyGrid:
      type: object
      additionalProperties: false
      properties:
        from_rad_s: { type: number, minimum: 0.0001, maximum: 10000, default: 0.05 }
        to_rad_s: { type: number, minimum: 0.0001, maximum: 10000, default: 25 }
        points: { type: integer, minimum: 2, maximum: 20000, default: 500 }
        spacing: { type: string, enum: [linear, log], default: linear }
    PsdConvention:
      type: string
      enum: [seed, two_sided_per_rad_s, one_sided_per_rad_s, one_sided_per_hz]
      default: one_sided_per_rad_s
      description: "seed = two-sided per rad/s with variance (1/2π)∫S dω; integrating the PSD over its abscissa (ω, or f = ω/2π for per Hz) gives the variance."
    PeakRange:
      type: array
      description: "[lo, hi] rad/s where the exact maximum of the rocking PSD (the `peak`, the stochastic minimax objective) is sought; default [1, 9], the App. VIII listing's frequencies."
      minItems: 2
      maxItems: 2
      items: { type: number, minimum: 0.0001, maximum: 10000 }
      default: [1, 9]
    LinearizeOptions:
      type: object
      additionalProperties: false
      properties:
        tolerance: { type: number, minimum: 1.0e-12, maximum: 0.1, default: 1.0e-7 }
        max_iterations: { type: integer, minimum: 1, maximum: 10000, default: 300 }
        relaxation: { type: number, minimum: 0.01, maximum: 1, default: 1, description: "First and largest relaxation of the σ update; the adaptive iteration halves and recovers it." }
        adaptive: { type: boolean, default: true, description: "false keeps the relaxation fixed and stops at the first unusable iterate." }
        anderson_depth: { type: integer, minimum: 0, maximum: 20, default: 5, description: "Anderson acceleration depth; 0 = plain relaxed iteration." }
        friction_width_in_s: { type: number, minimum: 0, maximum: 10, default: 0.05 }
    StochasticSpec:
      type: object
      additionalProperties: false
      required: [kind]
      description: Statistical linearization of the SCM (ch. 7). Give `speed_mph` (RMS + PSD) or `speeds_mph` (RMS vs speed).
      properties:
        kind: { type: string, const: stochastic }
        model: { type: string, enum: [scm], default: scm }
        speed_mph: { type: [number, "null"], minimum: 0.5, maximum: 150 }
        speeds_mph: { oneOf: [{ $ref: "#/components/schemas/SpeedRange" }, { type: "null" }] }
        vehicle: { $ref: "#/components/schemas/VehicleParams" }
        vehicle_preset: { $ref: "#/components/schemas/VehiclePreset" }
        track_psd: { $ref: "#/components/schemas/TrackPsdSpec" }
        frequency: { $ref: "#/components/schemas/FrequencyGrid" }
        convention: { $ref: "#/components/schemas/PsdConvention" }
        peak_range_rad_s: { $ref: "#/components/schemas/PeakRange" }
        linearization: { $ref: "#/components/schemas/LinearizeOptions" }
    StochasticOptimizeSpec:
      type: object
      additionalProperties: false
      required: [kind]
      description: Minimax of max_ω S_θc (eq. 8.1) over design variables (default Z = [K, K_h, C_t, C_c]).
      properties:
        kind: { type: string, const: stochastic_optimize }
        model: { type: string, enum: [scm], default: scm }
        speed_mph: { type: number, minimum: 0.5, maximum: 150, default: 17 }
        vehicle: { $ref: "#/components/schemas/VehicleParams" }
        vehicle_preset: { $ref: "#/components/schemas/VehiclePreset" }
        track_psd: { $ref: "#/components/schemas/TrackPsdSpec" }
        frequency: { $ref: "#/components/schemas/FrequencyGrid" }
        convention: { $ref: "#/components/schemas/PsdConvention" }
        peak_range_rad_s: { $ref: "#/components/schemas/PeakRange" }
        linearization: { $ref: "#/components/schemas/LinearizeOptions" }
        design:
          type: object
          additionalProperties: { $ref: "#/components/schemas/Bounds" }
        method: { type: string, enum: [pattern_search, rotating_coordinates, nelder_mead], default: rotating_coordinates }
        starts: { type: integer, minimum: 1, maximum: 100, default: 1 }
        seed: { type: integer, minimum: 0, default: 0 }
        max_evaluations: { type: integer, minimum: 1, maximum: 100000, default: 200 }
        initial_step: { type: number, minimum: 0.0001, maximum: 1, default: 0.1 }
        tolerance: { type: number, minimum: 0.000001, maximum: 1, default: 0.001 }
    MonteCarloSpec:
      type: object
      additionalProperties: false
      required: [kind]
      description: N seeded realizations of the filtered track noise driving the nonlinear SCM, compared with the linearization.
      properties:
        kind: { type: string, const: monte_carlo }
        model: { type: string, enum: [scm], default: scm }
        speed_mph: { type: number, minimum: 0.5, maximum: 150, default: 17 }
        vehicle: { $ref: "#/components/schemas/VehicleParams" }
        vehicle_preset: { $ref: "#/components/schemas/VehiclePreset" }
        track_psd: { $ref: "#/components/schemas/TrackPsdSpec" }
        realizations: { type: integer, minimum: 2, maximum: 10000, default: 20 }
        duration_s: { type: number, minimum: 1, maximum: 3600, default: 60 }
        discard_s: { type: number, minimum: 0, maximum: 3600, default: 10 }
        seed: { type: integer, minimum: 0, default: 0 }
        solver: { $ref: "#/components/schemas/SolverSpec", description: "Integration of each realization; RK4 without step_s takes the largest step that resolves the friction band (h·ρ ≤ 2.5, ρ the spectral radius of the stuck-friction linearization; ≈ 15 µs for the App. VIII car)." }
        segment_s: { type: number, minimum: 1, maximum: 3600, default: 20 }
        max_omega_rad_s: { type: number, minimum: 0.1, default: 25 }
        linearization: { $ref: "#/components/schemas/LinearizeOptions" }
    PeriodicResponseSpec:
      type: object
      additionalProperties: false
      required: [kind]
      description: Periodic response curve over speed by shooting and pseudo-arclength continuation, with Floquet stability and located bifurcations (docs/MODEL.md §13; SCM only so far).
      properties:
        kind: { type: string, const: periodic_response }
        model: { type: string, enum: [scm], default: scm }
        vehicle: { $ref: "#/components/schemas/VehicleParams" }
        vehicle_preset: { $ref: "#/components/schemas/VehiclePreset" }
        track: { $ref: "#/components/schemas/TrackSpec" }
        speeds_mph:
          type: object
          additionalProperties: false
          required: [from, to]
          properties:
            from: { type: number, minimum: 0.5, maximum: 150, default: 8 }
            to: { type: number, minimum: 0.5, maximum: 150, default: 25 }
        shooting:
          type: object
          additionalProperties: false
          properties:
            step_s: { type: [number, "null"], minimum: 0.00001, maximum: 0.005 }
            period_multiple: { type: integer, minimum: 1, maximum: 8, default: 1 }
            tolerance_in: { type: number, minimum: 0.00000000001, maximum: 0.001, default: 0.0000001 }
            max_iterations: { type: integer, minimum: 1, maximum: 100, default: 20 }
            fd_step_in: { type: number, minimum: 0.0000000001, maximum: 0.0001, default: 0.0000001 }
        continuation:
          type: object
          additionalProperties: false
          properties:
            initial_step: { type: number, minimum: 0.0001, maximum: 5, default: 0.25 }
            min_step: { type: number, minimum: 0.000001, maximum: 1, default: 0.001 }
            max_step: { type: number, minimum: 0.001, maximum: 5, default: 1 }
            max_points: { type: integer, minimum: 2, maximum: 5000, default: 400 }
            max_corrector_iterations: { type: integer, minimum: 2, maximum: 50, default: 10 }
            locate_tolerance_mph: { type: number, minimum: 0.0001, maximum: 1, default: 0.02 }
            start_periods: { type: integer, minimum: 0, maximum: 1000, default: 40 }
            method: { type: string, enum: [arclength, stable_branches], default: arclength, description: "arclength = pseudo-arclength through the folds; stable_branches = the stable responses up from `from` and down from `to` in steps of step_mph, each branch end bisected to locate_tolerance_mph (docs/MODEL.md §13)." }
            step_mph: { type: number, minimum: 0.01, maximum: 5, default: 0.5 }
    Distribution:
      description: A parameter's distribution over the fleet; mean / mode default to the nominal value (the spec's vehicle or track). Normal deviates below the parameter's physical bound are set to it (counted in the result's `floored`).
      oneOf:
        - type: object
          additionalProperties: false
          required: [dist, sd]
          properties:
            dist: { const: normal }
            mean: { type: [number, "null"], description: "null or absent: the nominal value" }
            sd: { type: number, exclusiveMinimum: 0 }
        - type: object
          additionalProperties: false
          required: [dist, low, high]
          properties:
            dist: { const: uniform }
            low: { type: number }
            high: { type: number }
        - type: object
          additionalProperties: false
          required: [dist, sd]
          properties:
            dist: { const: lognormal }
            mean: { type: [number, "null"], exclusiveMinimum: 0, description: "null or absent: the nominal value" }
            sd: { type: number, exclusiveMinimum: 0 }
        - type: object
          additionalProperties: false
          required: [dist, low, high]
          properties:
            dist: { const: triangular }
            low: { type: number }
            mode: { type: [number, "null"], description: "null or absent: the nominal value" }
            high: { type: number }
    FleetSpec:
      type: object
      additionalProperties: false
      required: [kind, uncertain]
      description: Probability that a car of a varied fleet exceeds the criteria, per speed (docs/MODEL.md §14). Every (car, speed) run is an independent task.
      properties:
        kind: { type: string, const: fleet }
        model: { $ref: "#/components/schemas/ModelKind" }
        speeds_mph: { $ref: "#/components/schemas/SpeedRange" }
        duration_s: { type: number, minimum: 0.01, maximum: 600, default: 15 }
        vehicle: { $ref: "#/components/schemas/VehicleParams" }
        vehicle_preset: { $ref: "#/components/schemas/VehiclePreset" }
        track: { $ref: "#/components/schemas/TrackSpec" }
        solver: { $ref: "#/components/schemas/SolverSpec" }
        criteria: { $ref: "#/components/schemas/CriteriaSpec" }
        initial: { $ref: "#/components/schemas/InitialCondition" }
        uncertain:
          type: object
          minProperties: 1
          maxProperties: 40
          description: Parameter (a vehicle parameter, cross_level_in or alignment_in) → its distribution.
          additionalProperties: { $ref: "#/components/schemas/Distribution" }
        correlations: { $ref: "#/components/schemas/Correlations" }
        samples: { type: integer, minimum: 2, maximum: 5000, default: 100 }
        sampling: { $ref: "#/components/schemas/Sampling" }
        seed: { type: integer, minimum: 0, default: 1 }
        rare_event:
          type: object
          additionalProperties: false
          description: "Subset simulation (Au & Beck 2001; modified Metropolis in standard-normal space) of P(a car exceeds `criterion` at some speed of the range), for probabilities too small for `samples` cars; the result's `rare_event` gives p, its coefficient of variation cv and the levels. Each level's cars are tasks. samples_per_level × p0 must be a whole number of chains ≥ 2 dividing samples_per_level."
          properties:
            method: { type: string, enum: [subset_simulation], default: subset_simulation }
            criterion: { $ref: "#/components/schemas/ExceedanceCriterion" }
            samples_per_level: { type: integer, minimum: 20, maximum: 20000, default: 1000 }
            p0: { type: number, minimum: 0.01, maximum: 0.5, default: 0.1 }
            max_levels: { type: integer, minimum: 1, maximum: 20, default: 6 }
    Sampling:
      type: string
      enum: [latin_hypercube, random, sobol]
      default: latin_hypercube
      description: "Design of the cars in the unit cube: Latin hypercube, independent uniform, or Owen-scrambled Sobol' points (seeded; best at a power-of-2 count)."
    ExceedanceCriterion:
      type: string
      enum: [roll_peak_to_peak, wheel_load]
      default: roll_peak_to_peak
      description: "roll_peak_to_peak: settled roll p-p above criteria.max_roll_peak_to_peak_deg; wheel_load: settled minimum wheel load below criteria.min_wheel_load_fraction."
    Correlations:
      type: array
      description: Correlations of the normal scores (Gaussian copula); the matrix must be positive definite.
      items:
        type: object
        additionalProperties: false
        required: [between, rho]
        properties:
          between: { type: array, items: { type: string }, minItems: 2, maxItems: 2 }
          rho: { type: number, exclusiveMinimum: -1, exclusiveMaximum: 1 }
    SobolSpec:
      type: object
      additionalProperties: false
      required: [kind, uncertain]
      description: First-order and total Sobol indices of a fleet measure over the speed range (Saltelli design, Saltelli 2010 / Jansen estimators, bootstrap intervals; docs/MODEL.md §14). Runs base_samples × (inputs + 2) cars.
      properties:
        kind: { type: string, const: sobol }
        model: { $ref: "#/components/schemas/ModelKind" }
        speeds_mph: { $ref: "#/components/schemas/SpeedRange" }
        duration_s: { type: number, minimum: 0.01, maximum: 600, default: 15 }
        vehicle: { $ref: "#/components/schemas/VehicleParams" }
        vehicle_preset: { $ref: "#/components/schemas/VehiclePreset" }
        track: { $ref: "#/components/schemas/TrackSpec" }
        solver: { $ref: "#/components/schemas/SolverSpec" }
        criteria: { $ref: "#/components/schemas/CriteriaSpec" }
        initial: { $ref: "#/components/schemas/InitialCondition" }
        uncertain:
          type: object
          minProperties: 1
          maxProperties: 40
          description: Independent inputs (parameter → distribution).
          additionalProperties: { $ref: "#/components/schemas/Distribution" }
        measure: { type: string, enum: [max_roll_peak_to_peak, max_abs_rock_angle, min_wheel_load], default: max_roll_peak_to_peak }
        base_samples: { type: integer, minimum: 8, maximum: 65536, default: 256 }
        sampling: { $ref: "#/components/schemas/Sampling" }
        bootstrap: { type: integer, minimum: 0, maximum: 10000, default: 200 }
        seed: { type: integer, minimum: 0, default: 1 }
        morris:
          type: object
          additionalProperties: false
          description: "Morris screening of the same inputs (grid levels at the centres of `levels` equiprobable strata of each marginal); the result's `morris` sets its μ* ranking beside the total indices (top_agrees, influential_agree, rank_correlation)."
          properties:
            trajectories: { type: integer, minimum: 1, maximum: 1000, default: 20 }
            levels: { type: integer, minimum: 2, maximum: 20, multipleOf: 2, default: 4 }
            seed: { type: integer, minimum: 0, default: 0 }
    Constraint:
      type: object
      additionalProperties: false
      required: [quantity]
      properties:
        quantity: { type: string, enum: [static_deflection_in, lateral_to_vertical_stiffness] }
        min: { type: [number, "null"] }
        max: { type: [number, "null"] }
    SpeedRange:
      type: object
      additionalProperties: false
      required: [from, to, step]
      description: Inclusive speed range [mph]; at most 2000 speeds; default 8–25 step 0.5.
      properties:
        from: { type: number, minimum: 0.5, maximum: 150 }
        to: { type: number, minimum: 0.5, maximum: 150 }
        step: { type: number, exclusiveMinimum: 0 }
    SteadyOptions:
      type: object
      additionalProperties: false
      properties:
        block_cycles: { type: integer, minimum: 1, maximum: 100, default: 4 }
        tolerance: { type: number, minimum: 0.000001, maximum: 1, default: 0.02 }
        min_duration_s: { type: number, minimum: 0, maximum: 600, default: 10 }
        max_duration_s: { type: number, minimum: 0.1, maximum: 600, default: 60 }
        jump_ratio: { type: number, minimum: 1, maximum: 100, default: 1.5 }
        jump_min_deg: { type: number, minimum: 0, maximum: 90, default: 0.5 }
    SolverSpec:
      type: object
      additionalProperties: false
      properties:
        method: { type: string, enum: [rk4, dopri5], default: rk4, description: "RK4 (fixed step, switching events located inside the step) or Dormand–Prince 5(4) with error control." }
        friction: { type: string, enum: [coulomb, regularized], default: coulomb, description: "Exact Coulomb friction (event-driven stick and slip) or the regularized reference law F₀ sat(v / friction_width_in_s)." }
        step_s: { type: [number, "null"], minimum: 0.000001, maximum: 0.01, description: "RK4 step; default MCM 0.005 s, SCM 0.001 s (the seed used 0.0025 s; docs/MODEL.md §6)." }
        rtol: { type: number, minimum: 1.0e-12, maximum: 0.01, default: 1.0e-6 }
        atol: { type: number, minimum: 1.0e-14, maximum: 0.01, default: 1.0e-8 }
        friction_width_in_s: { type: number, minimum: 0.000001, maximum: 10, default: 0.05, description: "Width of the regularized law (friction: regularized only)." }
        output_step_s: { type: number, minimum: 0.0001, maximum: 10, default: 0.02 }
        verify: { type: boolean, default: true, description: "Check convergence with a second run (RK4 at twice the step, Dopri5 at ten times the tolerances) and report it in `numerics`." }
        convergence_tol: { type: number, minimum: 0.000001, maximum: 1, default: 0.01, description: "Largest relative difference of the roll measures for numerics.converged." }
    CriteriaSpec:
      type: object
      additionalProperties: false
      properties:
        max_roll_peak_to_peak_deg: { type: number, minimum: 0, maximum: 90, default: 6 }
        min_wheel_load_fraction: { type: number, minimum: 0, maximum: 1, default: 0.1 }
        settle_s: { type: number, minimum: 0, maximum: 600, default: 5, description: "Settling time: criteria and the headline measures are taken over t ≥ settle_s (at most half the run); the whole run's are under whole_run." }
    TrackSpec:
      type: object
      additionalProperties: false
      properties:
        rail_length_ft: { type: number, default: 39 }
        cross_level_in: { type: number, default: 0.75 }
        right_rail_in: { type: [number, "null"] }
        left_rail_in: { type: [number, "null"] }
        alignment_in: { type: number, default: 0 }
        shape: { type: string, enum: [rectified_sine, fourier, profile], default: rectified_sine }
        alignment: { type: string, enum: [none, listing_app2], default: none, description: "listing_app2 adds the App. II listing's fundamental alignment Y = 0.1·(Z0/0.75)·cos ωt to both rails." }
        harmonics: { type: integer, minimum: 0, default: 3 }
        profile:
          type: [object, "null"]
          additionalProperties: false
          required: [z_r_in, z_l_in]
          properties:
            z_r_in: { type: array, items: { type: number } }
            z_l_in: { type: array, items: { type: number } }
            y_in: { type: array, items: { type: number } }
    VehiclePreset:
      type: string
      enum: [appendix_iv, appendix_viii]
      description: "Parameter set the spec's `vehicle` fields override: appendix_iv = Table IV.1 (default of simulate, sweep, sensitivity, optimize), appendix_viii = the App. VIII listing's car of chapters 7–8 (default of stochastic, stochastic_optimize, monte_carlo)."
    VehicleParams:
      type: object
      additionalProperties: false
      description: Vehicle parameters in the seed's units (in, lbf, s, rad); every field optional in a spec (defaults = GET /v1/vehicles/default).
      properties:
        m_c: { type: number, description: "Car body mass M_c [lbf·s²/in] (per truck: the planar model carries half the car)." }
        i_c: { type: number, description: "Car body roll inertia I_c [lbf·in·s²]." }
        m_t: { type: number, description: "Bolster mass M_t [lbf·s²/in]." }
        i_t: { type: number, description: "Bolster roll inertia I_t [lbf·in·s²]." }
        m_w: { type: number, description: "Wheelset + side frame mass M_w [lbf·s²/in] (SCM; MCM uses it only for static wheel load)." }
        i_w: { type: number, description: "Wheelset + side frame roll inertia I_w [lbf·in·s²] (SCM)." }
        b1: { type: number, description: "Car c.g. height above the centre plate b1 [in]." }
        b2: { type: number, description: "Car c.g. height above the side bearing b2 [in]." }
        c1: { type: number, description: "Bolster c.g. depth below the centre plate C1 [in]." }
        c2: { type: number, description: "Bolster c.g. depth below the side bearing C2 [in]." }
        d: { type: number, description: "Centre plate radius d [in]." }
        e: { type: number, description: "King pin to side bearing e [in]." }
        f: { type: number, description: "King pin to spring group f [in]." }
        h: { type: number, description: "Bolster c.g. to friction shoe centre h [in] (lever of the lateral suspension)." }
        w_b: { type: number, description: "Half distance of the wheel-rail contact points W_B [in]." }
        r1: { type: number, description: "Wheel radius r1 [in]." }
        r2: { type: number, description: "Bolster c.g. to axle r2 [in]." }
        k: { type: number, description: "Vertical spring group stiffness K, each side [lbf/in]." }
        k_h: { type: number, description: "Lateral suspension stiffness K_h [lbf/in]." }
        k_h_gib: { type: number, description: "Lateral suspension stiffness once the bolster is on the gib stop [lbf/in] (App. II: 197000)." }
        k_p: { type: number, description: "Centre plate contact stiffness K_p, each edge (SCM) [lbf/in]." }
        k_b: { type: number, description: "Side bearing contact stiffness K_b, each side (SCM) [lbf/in]." }
        k_g: { type: number, description: "Gib stop contact stiffness K_G (SCM) [lbf/in]." }
        k_pl: { type: number, description: "Lateral centre plate stiffness K_pL (SCM) [lbf/in]." }
        k_r: { type: number, description: "Rail vertical stiffness K_r, each rail (SCM) [lbf/in]." }
        k_rl: { type: number, description: "Rail lateral stiffness K_rL, each rail (SCM) [lbf/in]." }
        c_t: { type: number, description: "Truck viscous damping C_t, each side [lbf·s/in]." }
        c_c: { type: number, description: "Stabilizer viscous damping C_c (car body to side frame), each side [lbf·s/in]." }
        f_t: { type: number, description: "Truck friction force F_t (friction shoes) [lbf]." }
        f_c: { type: number, description: "Stabilizer friction force F_c (car body to side frame) [lbf]." }
        side_bearing_clearance: { type: number, description: "Side bearing clearance ε [in]." }
        gib_clearance: { type: number, description: "Gib clearance [in] (App. II: 0.375)." }
        flangeway_clearance: { type: number, description: "Lateral flangeway clearance of the wheelset between the rails (SCM) [in]; 0 = none." }
        g: { type: number, description: "Gravitational acceleration g [in/s²]." }
        scm_gib: { type: string, enum: [car_bolster, suspension], default: car_bolster, description: "Where the SCM's gib stop acts: car_bolster = between car body and bolster at the b2/C2 level (the seed's SCM, Table 5.1), suspension = on the bolster–side frame lateral suspension (where App. II puts the MCM's)." }
