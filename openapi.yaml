openapi: 3.1.0
info:
  title: ArtiSynth-RL environment server
  version: 0.1.0
  summary: Lumbar-spine musculoskeletal simulations as reinforcement-learning environments.
  description: |
    Hosts many independent simulations (`sim::env::Env`) and exposes them as Gymnasium-style
    environments: create, reset (seeded), step, read and set the state, and batches of many
    environments per request in JSON or a raw binary format.

    Conventions: JSON keys are snake_case. Vectors are in the world frame, the fixed sacrum
    frame (x anterior, y superior, z to the right), in SI units; angular velocities in rad/s;
    quaternions (w, x, y, z) with w >= 0. Observations are float32 (JSON numbers that are exact
    float32 values); rewards and infos are float64.

    Errors are `application/problem+json` (RFC 9457) with `type`, `title`, `status`, `detail`
    and, where one field is at fault, `field` (e.g. `action`, `config.max_steps`, `ids`).

    When the server runs with a token (`--token`, or several with `--tokens-file`), every route
    but `/health` needs `Authorization: Bearer TOKEN` (401 otherwise). An environment belongs to
    the token that created it: `GET /envs` lists one's own, and every route answers another
    token's environment 404, exactly as for an id that never existed. A token of the tokens file
    may have its own environment limit (429, like the server's `--max-envs`).

    Limits (`docs/operations.md`): request bodies over `--body-limit` are 413; a request that
    takes longer than `--request-timeout` is 503; a method a path does not take is 405 with
    `Allow`. Every request's body is read to its end before the route runs (a route that takes
    no body ignores it), so an HTTP/1.1 connection stays usable after every answer; an answer
    after which it does not (413, a body that could not be read, 503) says `connection: close`. an environment unused for `--idle-timeout`
    seconds is removed (a later call on its id is 404 saying it expired). A panic in an
    environment's code ends its episode like a divergence (`truncated`, `info.diverged`,
    `info.divergence: internal_error`); a reset recovers it.

    The viewer (`GET /viewer`, tag `viewer`) is a web page served by the server itself; it and
    its assets need no token (they hold no data: the page asks for the token and sends it). Its
    live updates come from `GET /envs/{id}/events` (server-sent events), which also accepts the
    token as the `token` query parameter, because a browser's `EventSource` cannot send headers;
    no other route reads the token from the URL, and logs show it as `token=REDACTED`.
  license:
    name: Apache-2.0
servers:
  - url: http://127.0.0.1:8080
security:
  - bearer: []
tags:
  - name: service
  - name: models
  - name: envs
  - name: batch
  - name: viewer

paths:
  /health:
    get:
      tags: [service]
      summary: Liveness, version and number of live environments (no token needed).
      security: []
      responses:
        "200":
          description: Up.
          content:
            application/json:
              schema:
                type: object
                required: [status, version, envs]
                properties:
                  status: { const: ok }
                  version: { type: string }
                  envs: { type: integer, minimum: 0 }
        "413": { $ref: "#/components/responses/TooLarge" }
        "503": { $ref: "#/components/responses/Timeout" }
  /openapi.yaml:
    get:
      tags: [service]
      summary: This document.
      responses:
        "200":
          description: The OpenAPI document.
          content:
            application/yaml: {}
        "401": { $ref: "#/components/responses/Unauthorized" }
        "413": { $ref: "#/components/responses/TooLarge" }
        "503": { $ref: "#/components/responses/Timeout" }
  /metrics:
    get:
      tags: [service]
      summary: Prometheus text-format metrics.
      description: |
        `artisynth_http_requests_total{method,route,status}`,
        `artisynth_http_request_duration_seconds{method,route}` (histogram),
        `artisynth_env_steps_total`, `artisynth_env_resets_total`,
        `artisynth_env_diverged_steps_total`, `artisynth_envs_created_total`,
        `artisynth_envs_deleted_total`, `artisynth_envs_expired_total`,
        `artisynth_envs_dropped_total`, `artisynth_env_reset_draws_prepared_total`,
        `artisynth_env_steps_completed_between_total`, `artisynth_envs_live` (gauge).
      responses:
        "200":
          description: Metrics.
          content:
            text/plain: {}
        "401": { $ref: "#/components/responses/Unauthorized" }
        "413": { $ref: "#/components/responses/TooLarge" }
        "503": { $ref: "#/components/responses/Timeout" }

  /models:
    get:
      tags: [models]
      summary: The shipped models (`lumbar-spine`, the default, and `point2point`).
      responses:
        "200":
          description: Models, default first.
          content:
            application/json:
              schema:
                type: object
                required: [models]
                properties:
                  models:
                    type: array
                    items: { $ref: "#/components/schemas/ModelSummary" }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "413": { $ref: "#/components/responses/TooLarge" }
        "503": { $ref: "#/components/responses/Timeout" }
  /models/{name}:
    get:
      tags: [models]
      summary: One model with its bodies, muscle groups, default config and spaces.
      parameters:
        - name: name
          in: path
          required: true
          schema: { type: string, examples: [lumbar-spine] }
      responses:
        "200":
          description: The model.
          content:
            application/json:
              schema: { $ref: "#/components/schemas/ModelDetail" }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "404": { $ref: "#/components/responses/NotFound" }
        "413": { $ref: "#/components/responses/TooLarge" }
        "503": { $ref: "#/components/responses/Timeout" }

  /envs:
    post:
      tags: [envs]
      summary: Create an environment (it starts reset).
      requestBody:
        required: false
        content:
          application/json:
            schema:
              type: object
              additionalProperties: false
              properties:
                model: { type: string, default: lumbar-spine }
                seed: { type: integer, minimum: 0, description: Seeds the random stream. }
                config: { $ref: "#/components/schemas/EnvConfig" }
      responses:
        "201":
          description: Created. `Location` is `/envs/{id}`.
          content:
            application/json:
              schema:
                type: object
                required: [id, model, config, observation_space, action_space, action_names, action_of]
                properties:
                  id: { $ref: "#/components/schemas/EnvId" }
                  model: { type: string }
                  config: { $ref: "#/components/schemas/EnvConfig" }
                  observation_space: { $ref: "#/components/schemas/BoxSpace" }
                  action_space: { $ref: "#/components/schemas/BoxSpace" }
                  action_names: { type: array, items: { type: string } }
                  action_of: { $ref: "#/components/schemas/ActionOf" }
        "400": { $ref: "#/components/responses/Malformed" }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "404": { $ref: "#/components/responses/NotFound" }
        "413": { $ref: "#/components/responses/TooLarge" }
        "415": { $ref: "#/components/responses/UnsupportedMediaType" }
        "422": { $ref: "#/components/responses/Invalid" }
        "429": { $ref: "#/components/responses/TooManyEnvs" }
        "503": { $ref: "#/components/responses/Timeout" }
    get:
      tags: [envs]
      summary: Every live environment of the caller's token (every one without authentication).
      responses:
        "200":
          description: Environments by id.
          content:
            application/json:
              schema:
                type: object
                required: [envs]
                properties:
                  envs:
                    type: array
                    items: { $ref: "#/components/schemas/EnvSummary" }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "413": { $ref: "#/components/responses/TooLarge" }
        "503": { $ref: "#/components/responses/Timeout" }
  /envs/{id}:
    parameters:
      - $ref: "#/components/parameters/EnvId"
    get:
      tags: [envs]
      summary: One environment's counters and configuration.
      responses:
        "200":
          description: The environment.
          content:
            application/json:
              schema:
                allOf:
                  - $ref: "#/components/schemas/EnvSummary"
                  - type: object
                    required: [config]
                    properties:
                      config: { $ref: "#/components/schemas/EnvConfig" }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "404": { $ref: "#/components/responses/NotFound" }
        "413": { $ref: "#/components/responses/TooLarge" }
        "503": { $ref: "#/components/responses/Timeout" }
    delete:
      tags: [envs]
      summary: Delete the environment (a later call on its id is 404).
      responses:
        "204": { description: Deleted. }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "404": { $ref: "#/components/responses/NotFound" }
        "413": { $ref: "#/components/responses/TooLarge" }
        "503": { $ref: "#/components/responses/Timeout" }
  /envs/{id}/spaces:
    parameters:
      - $ref: "#/components/parameters/EnvId"
    get:
      tags: [envs]
      summary: Observation and action spaces.
      responses:
        "200":
          description: Spaces.
          content:
            application/json:
              schema:
                type: object
                required: [observation_space, action_space, action_names, action_of]
                properties:
                  observation_space: { $ref: "#/components/schemas/BoxSpace" }
                  action_space: { $ref: "#/components/schemas/BoxSpace" }
                  action_names: { type: array, items: { type: string } }
                  action_of: { $ref: "#/components/schemas/ActionOf" }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "404": { $ref: "#/components/responses/NotFound" }
        "413": { $ref: "#/components/responses/TooLarge" }
        "503": { $ref: "#/components/responses/Timeout" }
  /envs/{id}/reset:
    parameters:
      - $ref: "#/components/parameters/EnvId"
    post:
      tags: [envs]
      summary: Start an episode.
      description: |
        The body may be absent, empty or `{}`. A seed re-seeds the environment's random stream
        (the same seed gives the same target and observation, bit for bit); without one the
        stream goes on. `options.target` fixes the target instead of drawing it.
      requestBody:
        required: false
        content:
          application/json:
            schema:
              type: object
              additionalProperties: false
              properties:
                seed: { type: integer, minimum: 0 }
                options:
                  type: object
                  additionalProperties: false
                  properties:
                    target:
                      oneOf:
                        - $ref: "#/components/schemas/SpineTarget"
                        - $ref: "#/components/schemas/PointTarget"
      responses:
        "200":
          description: The first observation.
          content:
            application/json:
              schema:
                type: object
                required: [observation, info]
                properties:
                  observation: { $ref: "#/components/schemas/Observation" }
                  info: { $ref: "#/components/schemas/ResetInfo" }
        "400": { $ref: "#/components/responses/Malformed" }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "404": { $ref: "#/components/responses/NotFound" }
        "413": { $ref: "#/components/responses/TooLarge" }
        "415": { $ref: "#/components/responses/UnsupportedMediaType" }
        "422": { $ref: "#/components/responses/Invalid" }
        "503": { $ref: "#/components/responses/Timeout" }
  /envs/{id}/step:
    parameters:
      - $ref: "#/components/parameters/EnvId"
    post:
      tags: [envs]
      summary: Advance one control step.
      description: |
        Finite excitations outside [0, 1] are clipped and counted in `info.clipped`; a wrong
        length or a non-finite value (JSON can only spell one as e.g. `1e999`) is 422 naming
        `action`. A diverging simulation ends its episode: `truncated` with `info.diverged`.
        `{"controller": "fdat"}` instead of an action lets the FDAT controller (forward-dynamics
        assisted tracking, `sim::env::Env::step_fdat`) choose the excitations; the response then
        also carries `fdat` (its excitations, solve times, QP iterations and objective). On a
        diverged simulation FDAT has no solution: 422 naming `controller` (reset first).
      requestBody:
        required: true
        content:
          application/json:
            schema:
              type: object
              additionalProperties: false
              properties:
                action: { $ref: "#/components/schemas/Action" }
                controller: { type: string, enum: [fdat] }
      responses:
        "200":
          description: The transition (plus `fdat` with the FDAT controller).
          content:
            application/json:
              schema:
                allOf:
                  - $ref: "#/components/schemas/Transition"
                  - type: object
                    properties:
                      fdat: { $ref: "#/components/schemas/FdatReport" }
        "400": { $ref: "#/components/responses/Malformed" }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "404": { $ref: "#/components/responses/NotFound" }
        "413": { $ref: "#/components/responses/TooLarge" }
        "415": { $ref: "#/components/responses/UnsupportedMediaType" }
        "422": { $ref: "#/components/responses/Invalid" }
        "503": { $ref: "#/components/responses/Timeout" }
  /envs/{id}/track:
    parameters:
      - $ref: "#/components/parameters/EnvId"
    post:
      tags: [envs]
      summary: FDAT's excitations for the current state and target, without stepping.
      description: |
        The forward-dynamics assisted tracking controller (`sim::env::Env::track`): the
        excitations, one per muscle fascicle, that it would apply now, and what the solve cost.
        Nothing is stepped (the QP's warm start is kept). On a diverged simulation FDAT has no
        solution: 422 naming `controller` (reset first). No request body.
      responses:
        "200":
          description: The FDAT solution.
          content:
            application/json:
              schema:
                type: object
                required: [action, solve_time_us, qp_time_us, iterations, objective]
                properties:
                  action:
                    type: array
                    items: { type: number, minimum: 0, maximum: 1 }
                  solve_time_us: { type: number, minimum: 0 }
                  qp_time_us: { type: number, minimum: 0 }
                  iterations: { type: integer, minimum: 0 }
                  objective: { type: number }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "404": { $ref: "#/components/responses/NotFound" }
        "413": { $ref: "#/components/responses/TooLarge" }
        "422": { $ref: "#/components/responses/Invalid" }
        "503": { $ref: "#/components/responses/Timeout" }
  /envs/{id}/hold:
    parameters:
      - $ref: "#/components/parameters/EnvId"
    get:
      tags: [envs]
      summary: Whether the muscles can hold the current target at rest at all.
      description: |
        Statics (`sim::statics`), independent of any controller: the spine is put in the target
        posture at rest (L1..L5 at their target orientations, no spring translation) and a box QP
        finds the activations in [0, 1] that best balance, about every joint, the moments of
        gravity, the loads, the springs and the muscles. A residual above `tolerance_nm` proves
        that no controller can keep the spine at this target. Costs a few milliseconds; nothing
        is stepped. Only tasks with a posture target (the spine) have it: 422 naming `model`
        otherwise.
      responses:
        "200":
          description: The best static balance of the target posture.
          content:
            application/json:
              schema:
                type: object
                required: [holdable, residual_nm, tolerance_nm, worst_joint, passive_nm, saturated, activation]
                properties:
                  holdable: { type: boolean }
                  residual_nm: { type: number, minimum: 0 }
                  tolerance_nm: { type: number, minimum: 0 }
                  worst_joint:
                    type: [string, "null"]
                    description: The joint with the largest residual; null when holdable.
                  passive_nm: { type: number, minimum: 0 }
                  saturated: { type: integer, minimum: 0 }
                  activation:
                    type: array
                    items: { type: number, minimum: 0, maximum: 1 }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "404": { $ref: "#/components/responses/NotFound" }
        "413": { $ref: "#/components/responses/TooLarge" }
        "422": { $ref: "#/components/responses/Invalid" }
        "503": { $ref: "#/components/responses/Timeout" }
  /envs/{id}/state:
    parameters:
      - $ref: "#/components/parameters/EnvId"
    get:
      tags: [envs]
      summary: Full state snapshot.
      responses:
        "200":
          description: Time, step, every body, the target, every muscle.
          content:
            application/json:
              schema: { $ref: "#/components/schemas/StateSnapshot" }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "404": { $ref: "#/components/responses/NotFound" }
        "413": { $ref: "#/components/responses/TooLarge" }
        "503": { $ref: "#/components/responses/Timeout" }
    put:
      tags: [envs]
      summary: Set dynamic bodies' poses and velocities (and optionally activations).
      description: Everything is checked before anything changes.
      requestBody:
        required: true
        content:
          application/json:
            schema: { $ref: "#/components/schemas/SetState" }
      responses:
        "200":
          description: The observation of the new state.
          content:
            application/json:
              schema:
                type: object
                required: [observation]
                properties:
                  observation: { $ref: "#/components/schemas/Observation" }
        "400": { $ref: "#/components/responses/Malformed" }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "404": { $ref: "#/components/responses/NotFound" }
        "413": { $ref: "#/components/responses/TooLarge" }
        "415": { $ref: "#/components/responses/UnsupportedMediaType" }
        "422": { $ref: "#/components/responses/Invalid" }
        "503": { $ref: "#/components/responses/Timeout" }

  /batch/step:
    post:
      tags: [batch]
      summary: Step many environments in parallel.
      description: |
        Arrays come back in request order. Ids must be unique (422 `ids`); an unknown id is 404
        naming it (field `ids`); one action row per id (422 `actions`). Input errors are found
        before any environment is stepped. With `autoreset`, an environment whose episode ended
        (terminated or truncated) is reset in the same call without a seed (its random stream
        goes on): its `observations` row is the new episode's first, its `infos` entry the
        reset's info, and `final_observations` / `final_infos` hold the ended episode's last
        (null where no episode ended; both arrays present only with autoreset).

        The muscles' forward stage of each new state (their paths, lengths and forces, which no
        answer field needs) is done after the answer, between requests, or by the environment's
        next request: the trajectories are those of single steps, bit for bit. One thing is
        reported a step later than by `/envs/{id}/step`: muscle forces that come out non-finite
        while the bodies' state is finite (a degenerate muscle path) are a divergence of the
        environment's next step.

        Request and response may also be the binary format `application/x-artisynth-batch`
        (Content-Type for the request, Accept for the response), specified in
        `docs/batch-encoding.md`.
      requestBody:
        required: true
        content:
          application/json:
            schema:
              type: object
              required: [ids, actions]
              additionalProperties: false
              properties:
                ids: { type: array, items: { $ref: "#/components/schemas/EnvId" } }
                actions: { type: array, items: { $ref: "#/components/schemas/Action" } }
                autoreset: { type: boolean, default: false }
          application/x-artisynth-batch:
            schema: { type: string, contentEncoding: binary }
      responses:
        "200":
          description: Results in request order.
          content:
            application/json:
              schema: { $ref: "#/components/schemas/BatchStep" }
            application/x-artisynth-batch:
              schema: { type: string, contentEncoding: binary }
        "400": { $ref: "#/components/responses/Malformed" }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "404": { $ref: "#/components/responses/NotFound" }
        "413": { $ref: "#/components/responses/TooLarge" }
        "415": { $ref: "#/components/responses/UnsupportedMediaType" }
        "422": { $ref: "#/components/responses/Invalid" }
        "503": { $ref: "#/components/responses/Timeout" }
  /batch/reset:
    post:
      tags: [batch]
      summary: Reset many environments in parallel.
      description: The request is JSON; the response may be binary (Accept).
      requestBody:
        required: true
        content:
          application/json:
            schema:
              type: object
              required: [ids]
              additionalProperties: false
              properties:
                ids: { type: array, items: { $ref: "#/components/schemas/EnvId" } }
                seeds:
                  type: array
                  description: One seed (or null) per id.
                  items: { type: [integer, "null"], minimum: 0 }
      responses:
        "200":
          description: Results in request order.
          content:
            application/json:
              schema:
                type: object
                required: [observations, infos]
                properties:
                  observations: { type: array, items: { $ref: "#/components/schemas/Observation" } }
                  infos: { type: array, items: { $ref: "#/components/schemas/ResetInfo" } }
            application/x-artisynth-batch:
              schema: { type: string, contentEncoding: binary }
        "400": { $ref: "#/components/responses/Malformed" }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "404": { $ref: "#/components/responses/NotFound" }
        "413": { $ref: "#/components/responses/TooLarge" }
        "415": { $ref: "#/components/responses/UnsupportedMediaType" }
        "422": { $ref: "#/components/responses/Invalid" }
        "503": { $ref: "#/components/responses/Timeout" }

  /envs/{id}/events:
    parameters:
      - $ref: "#/components/parameters/EnvId"
      - name: fps
        in: query
        required: false
        description: Most frames per second (clamped to 1..60).
        schema: { type: integer, default: 30 }
      - name: token
        in: query
        required: false
        description: >
          The bearer token, for clients that cannot send headers (`EventSource`). Accepted on this
          route only; prefer the header.
        schema: { type: string }
    get:
      tags: [viewer]
      summary: Live state of one environment as server-sent events.
      description: |
        A stream (`text/event-stream`) that sends a `frame` event at once and then whenever the
        environment was stepped, reset or had its state set (the server polls its counters, at
        most `fps` times per second, and copies the state under its lock), comments
        (`: keep-alive`) every 15 s while nothing happens, and a last `end` event
        `{"reason": "deleted" | "shutdown" | "error", "detail"}` when the environment is deleted
        (or expires), the server shuts down, or the state cannot be read. Watching does not count
        as using an environment (it still expires when nobody steps it). The first event carries
        `retry: 2000`. Replay files of the viewer (`server/viewer/REPLAY.md`) hold the same frames.
      security:
        - bearer: []
        - token: []
      responses:
        "200":
          description: The event stream; each event's `data` is JSON (an EventFrame or an EventEnd).
          content:
            text/event-stream:
              schema:
                description: One event of the stream.
                oneOf:
                  - type: object
                    required: [event, data]
                    properties:
                      event: { const: frame }
                      data:
                        type: string
                        contentMediaType: application/json
                        contentSchema: { $ref: "#/components/schemas/EventFrame" }
                      retry: { type: integer, description: "2000 (ms), on the first frame." }
                  - type: object
                    required: [event, data]
                    properties:
                      event: { const: end }
                      data:
                        type: string
                        contentMediaType: application/json
                        contentSchema: { $ref: "#/components/schemas/EventEnd" }
        "400": { $ref: "#/components/responses/Malformed" }
        "401": { $ref: "#/components/responses/Unauthorized" }
        "404": { $ref: "#/components/responses/NotFound" }
        "413": { $ref: "#/components/responses/TooLarge" }
        "503": { $ref: "#/components/responses/Timeout" }
  /viewer:
    get:
      tags: [viewer]
      summary: The live viewer, a web page (no token needed).
      description: |
        Draws an environment's vertebrae, target pose (a ghost) and muscles (coloured by
        activation) in sagittal, frontal, top and rotatable 3-D views, with plots of the distance
        to the target, the reward terms and the excitation by muscle group, live (the picked
        environment's current state from `/envs/{id}/state` at once, then `/envs/{id}/events`)
        or replayed from an episode file. `?env=ID` opens that environment.
        Plain HTML, ES modules and Canvas 2D, embedded in the binary (works offline); sent with a
        `Content-Security-Policy` that allows this origin only (no inline code).
      security: []
      parameters:
        - name: env
          in: query
          required: false
          description: The environment to show first.
          schema: { type: integer }
      responses:
        "200":
          description: The page.
          content:
            text/html: {}
        "413": { $ref: "#/components/responses/TooLarge" }
        "503": { $ref: "#/components/responses/Timeout" }
  /viewer/:
    get:
      tags: [viewer]
      summary: The viewer page, the same as `/viewer` (no token needed).
      security: []
      parameters:
        - name: env
          in: query
          required: false
          description: The environment to show first.
          schema: { type: integer }
      responses:
        "200":
          description: The page.
          content:
            text/html: {}
        "413": { $ref: "#/components/responses/TooLarge" }
        "503": { $ref: "#/components/responses/Timeout" }
  /viewer/{file}:
    get:
      tags: [viewer]
      summary: The viewer's scripts, style sheet and icon (no token needed).
      security: []
      parameters:
        - name: file
          in: path
          required: true
          schema: { enum: [index.html, style.css, app.js, api.js, scene.js, geometry.js, plots.js, replay.js, favicon.svg] }
      responses:
        "200":
          description: The file, with its content type.
        "404": { $ref: "#/components/responses/NotFound" }
        "413": { $ref: "#/components/responses/TooLarge" }
        "503": { $ref: "#/components/responses/Timeout" }

components:
  securitySchemes:
    bearer:
      type: http
      scheme: bearer
    token:
      type: apiKey
      in: query
      name: token
      description: The bearer token as a query parameter; `GET /envs/{id}/events` only.
  parameters:
    EnvId:
      name: id
      in: path
      required: true
      schema: { $ref: "#/components/schemas/EnvId" }
  responses:
    Malformed:
      description: "Malformed body (bad JSON, bad binary header). Problem type `urn:artisynth:problem:malformed-request`."
      content:
        application/problem+json:
          schema: { $ref: "#/components/schemas/Problem" }
    Unauthorized:
      description: "Missing or wrong bearer token. `urn:artisynth:problem:unauthorized`."
      content:
        application/problem+json:
          schema: { $ref: "#/components/schemas/Problem" }
    NotFound:
      description: "No such environment (the detail says when it expired), or one of another token, model or route. `urn:artisynth:problem:not-found`."
      content:
        application/problem+json:
          schema: { $ref: "#/components/schemas/Problem" }
    TooLarge:
      description: "Body over `--body-limit` (on every route: every body is read before the route runs). `urn:artisynth:problem:payload-too-large`; announces `connection: close`."
      content:
        application/problem+json:
          schema: { $ref: "#/components/schemas/Problem" }
    UnsupportedMediaType:
      description: "A body in a media type the route does not read (JSON routes read `application/json`, `+json` types, or a body without a content type). `urn:artisynth:problem:unsupported-media-type`."
      content:
        application/problem+json:
          schema: { $ref: "#/components/schemas/Problem" }
    Invalid:
      description: "Well-formed but unacceptable: wrong action length, non-finite number, unknown or out-of-range config key, duplicate ids. `urn:artisynth:problem:invalid-input`."
      content:
        application/problem+json:
          schema: { $ref: "#/components/schemas/Problem" }
    TooManyEnvs:
      description: "Over `--max-envs`, or over the token's own limit (tokens file). `urn:artisynth:problem:too-many-environments`."
      content:
        application/problem+json:
          schema: { $ref: "#/components/schemas/Problem" }
    Timeout:
      description: "The request (its body included) took longer than `--request-timeout`. `urn:artisynth:problem:http-error`; announces `connection: close`."
      content:
        application/problem+json:
          schema: { $ref: "#/components/schemas/Problem" }
  schemas:
    Problem:
      type: object
      required: [type, title, status, detail]
      properties:
        type: { type: string, examples: ["urn:artisynth:problem:invalid-input"] }
        title: { type: string }
        status: { type: integer }
        detail: { type: string }
        field: { type: string, description: "The offending field, e.g. `action` or `config.max_steps`." }
    EnvId:
      type: integer
      format: uint64
      minimum: 1
      description: Allocated sequentially from 1, never reused within a server process.
    Observation:
      type: array
      items: { type: number, format: float }
    Action:
      type: array
      description: One value per action element (spine `muscles` mode - 210 excitations in [0, 1]).
      items: { type: number }
    BoxSpace:
      type: object
      required: [type, shape, dtype, low, high]
      properties:
        type: { const: Box }
        shape: { type: array, items: { type: integer }, minItems: 1, maxItems: 1 }
        dtype: { const: float32 }
        low: { type: array, items: { type: number } }
        high: { type: array, items: { type: number } }
    ActionOf:
      type: array
      items: { type: integer, minimum: 0 }
      description: |
        For each fascicle (muscle, in the model's order), the index of the action element that
        drives it: `[0, 1, ..., n-1]` in `muscles` mode, the fascicle's `GROUP_side` element in
        `groups` mode, its `GROUP_LOWEST-HIGHEST` element in `spans` mode. The excitations applied
        are `clip(action)[action_of]`.
    EnvConfig:
      type: object
      additionalProperties: false
      description: Task configuration; absent keys take their defaults, unknown keys are 422.
      properties:
        max_steps: { type: integer, minimum: 1, maximum: 100000, default: 30 }
        terminate_on_success: { type: boolean, default: true }
        success_threshold_deg: { type: number, minimum: 0, maximum: 180, default: 1.0 }
        success_threshold_m: { type: number, minimum: 0, maximum: 1, default: 0.01 }
        bonus: { type: number, minimum: -1000000, maximum: 1000000, default: 1.0 }
        weights:
          type: object
          additionalProperties: false
          properties:
            w_u: { type: number, minimum: 0, maximum: 1000000, default: 1.0 }
            w_d: { type: number, minimum: 0, maximum: 1000000, default: 0.001 }
            w_r: { type: number, minimum: 0, maximum: 1000000, default: 0.01 }
        delta_t: { type: number, minimum: 0.000001, maximum: 1000, default: 0.005, description: "Delta_t of phi_u = d^2 / (2 Delta_t), s (task v0: 1.0; 0.01 until 2026-12-16)." }
        tracking_scale: { enum: [degrees, literal], default: degrees, description: "degrees: d in degrees, FDAT minimizes the reward's own terms; literal (task v0): d in radians, ArtiSynth's FDAT QP (docs/model.md)." }
        tracking_penalty: { enum: [squared, linear, log], default: squared, description: "Form of the reward's distance term: squared, the paper's phi_u = d^2 / (2 delta_t); linear, phi_u = |d|; log, phi_u = ln(1 + |d|) (linear and log are training options; FDAT's QP keeps the squared form; docs/model.md)." }
        target_range:
          type: object
          additionalProperties: false
          description: "[low, high] degrees, low <= high. Default: the lumbar flexion-extension range of motion; the original code's was flexion [-30, 30]."
          properties:
            flexion_deg: { type: array, items: { type: number, minimum: -60, maximum: 60 }, minItems: 2, maxItems: 2, default: [-16, 52] }
            lateral_bending_deg: { type: array, items: { type: number, minimum: -40, maximum: 40 }, minItems: 2, maxItems: 2, default: [0, 0] }
            axial_rotation_deg: { type: array, items: { type: number, minimum: -40, maximum: 40 }, minItems: 2, maxItems: 2, default: [0, 0] }
        target_sampling: { enum: [holdable, uniform], default: holdable, description: "holdable: uniform in target_range, kept only if the muscles can hold it at rest with every activation at most hold_max_activation (at most 64 draws, else the neutral posture); uniform: any." }
        hold_max_activation: { type: number, exclusiveMinimum: 0, maximum: 1, default: 0.9 }
        target_half_extent_m: { type: number, minimum: 0, maximum: 0.3, default: 0.1 }
        observation: { enum: [paper, full], default: paper }
        action: { enum: [muscles, groups, spans], default: muscles, description: "muscles: one excitation per fascicle; groups: per muscle group and side; spans: per muscle group and the bodies its fascicles span (lowest-highest), both sides together." }
        strength: { enum: [paper, myotorso], default: paper, description: "paper: per group, Christophy et al. 2012 x 100/46.6 (18,255 N); myotorso: the model file's (9,427 N)." }
        force_scale: { type: number, exclusiveMinimum: 0, maximum: 10, default: 1.0, description: "Multiplier on the chosen strength." }
        fdat:
          type: object
          additionalProperties: false
          properties:
            tau: { type: number, exclusiveMinimum: 0, maximum: 10, default: 0.03, description: "Time constant, s: v* = error to the reference / tau + the reference's velocity." }
            approach_time: { type: number, minimum: 0, maximum: 10, default: 0.4, description: "Length of FDAT's minimum-jerk approach from the pose where it starts (the first FDAT step after a reset or a state change) to the target, s; 0 tracks the target from the first step." }
            w_u: { type: [number, "null"], minimum: 0, maximum: 1000000 }
            w_d: { type: [number, "null"], minimum: 0, maximum: 1000000 }
            w_r: { type: [number, "null"], minimum: 0, maximum: 1000000 }
    SpineTarget:
      type: object
      required: [flexion_deg, lateral_bending_deg, axial_rotation_deg]
      additionalProperties: false
      properties:
        flexion_deg: { type: number, minimum: -60, maximum: 60 }
        lateral_bending_deg: { type: number, minimum: -40, maximum: 40 }
        axial_rotation_deg: { type: number, minimum: -40, maximum: 40 }
    PointTarget:
      type: object
      required: [position]
      additionalProperties: false
      properties:
        position: { type: array, items: { type: number }, minItems: 3, maxItems: 3 }
    ResetInfo:
      type: object
      required: [target, distance]
      properties:
        seed: { type: integer }
        target:
          oneOf:
            - $ref: "#/components/schemas/SpineTarget"
            - $ref: "#/components/schemas/PointTarget"
        distance: { type: number, description: "Task unit (spine degrees, point2point metres)." }
        distance_deg: { type: number }
        distance_m: { type: number }
        holdable: { type: boolean, description: "Spine: whether the muscles can hold the target at rest with every activation at most config.hold_max_activation." }
    StepInfo:
      type: object
      required: [distance, phi_u, phi_d, phi_r, bonus, success, step, time, clipped, diverged]
      properties:
        distance: { type: number }
        distance_deg: { type: number }
        distance_m: { type: number }
        phi_u: { type: number, description: "d^2 / (2 delta_t) (|d| with tracking_penalty linear, ln(1 + |d|) with log), d in degrees (tracking_scale degrees), radians (literal) or metres (point2point)." }
        phi_d: { type: number, description: "||a_t - a_{t-1}||^2 / 2." }
        phi_r: { type: number, description: "||a_t||^2 / 2." }
        bonus: { type: number }
        success: { type: boolean }
        step: { type: integer }
        time: { type: number }
        clipped: { type: integer, description: "Action values clipped into [0, 1]." }
        diverged: { type: boolean, description: "The episode ended because the simulation diverged or its code failed (then `truncated`); reset to go on." }
        divergence:
          enum: [non_finite, speed, distance, singular, internal_error]
          description: "Why, when diverged: a simulation reason, or `internal_error` when a panic in the environment's code ended the episode (the environment is kept; a reset recovers it)."
    Transition:
      type: object
      required: [observation, reward, terminated, truncated, info]
      properties:
        observation: { $ref: "#/components/schemas/Observation" }
        reward: { type: number }
        terminated: { type: boolean }
        truncated: { type: boolean }
        info: { $ref: "#/components/schemas/StepInfo" }
    FdatReport:
      type: object
      required: [excitation, solve_time_us, qp_time_us, iterations, objective]
      properties:
        excitation: { type: array, items: { type: number }, description: "One per fascicle, in [0, 1]." }
        solve_time_us: { type: number, description: Linearization and QP wall time. }
        qp_time_us: { type: number }
        iterations: { type: integer }
        objective: { type: number }
    BatchStep:
      type: object
      required: [observations, rewards, terminated, truncated, infos]
      properties:
        observations: { type: array, items: { $ref: "#/components/schemas/Observation" } }
        rewards: { type: array, items: { type: number } }
        terminated: { type: array, items: { type: boolean } }
        truncated: { type: array, items: { type: boolean } }
        infos:
          type: array
          items:
            oneOf:
              - $ref: "#/components/schemas/StepInfo"
              - $ref: "#/components/schemas/ResetInfo"
        final_observations:
          type: array
          items:
            oneOf:
              - $ref: "#/components/schemas/Observation"
              - type: "null"
        final_infos:
          type: array
          items:
            oneOf:
              - $ref: "#/components/schemas/StepInfo"
              - type: "null"
    EnvSummary:
      type: object
      required: [id, model, step, total_steps, episodes, age_s, idle_s]
      properties:
        id: { $ref: "#/components/schemas/EnvId" }
        model: { type: string }
        step: { type: integer, description: Steps in the current episode. }
        total_steps: { type: integer }
        episodes: { type: integer }
        age_s: { type: number }
        idle_s: { type: number }
    Body:
      type: object
      required: [name, position, orientation]
      properties:
        name: { type: string }
        kind: { enum: [fixed, dynamic, kinematic], description: In snapshots only. }
        position: { type: array, items: { type: number }, minItems: 3, maxItems: 3 }
        orientation: { type: array, items: { type: number }, minItems: 4, maxItems: 4, description: "(w, x, y, z), w >= 0." }
        velocity: { type: array, items: { type: number }, minItems: 3, maxItems: 3, default: [0, 0, 0] }
        angular_velocity: { type: array, items: { type: number }, minItems: 3, maxItems: 3, default: [0, 0, 0] }
    StateSnapshot:
      type: object
      required: [time, step, model, bodies, target, muscles, diverged]
      properties:
        time: { type: number }
        step: { type: integer }
        model: { type: string }
        bodies: { type: array, items: { $ref: "#/components/schemas/Body" } }
        target:
          type: object
          properties:
            target:
              oneOf:
                - $ref: "#/components/schemas/SpineTarget"
                - $ref: "#/components/schemas/PointTarget"
            orientations:
              type: array
              description: "[body name, (w, x, y, z)] pairs (spine: L1..L5)."
              items: { type: array, prefixItems: [{ type: string }, { type: array, items: { type: number } }] }
            position: { type: array, items: { type: number } }
        muscles:
          type: array
          items:
            type: object
            properties:
              name: { type: string }
              group: { type: string }
              side: { enum: [left, right, center] }
              excitation: { type: number }
              activation: { type: number }
              length: { type: number }
              velocity: { type: number }
              force: { type: number }
              path: { type: array, items: { type: array, items: { type: number } } }
        diverged: { type: boolean }
    EventFrame:
      type: object
      description: |
        A `frame` event of `/envs/{id}/events`: the state snapshot (velocities, muscle lengths
        and speeds left out; positions rounded to 10 um, quaternions, excitations and activations
        to 1e-6, forces to 1e-3 N) with the environment's counters and what its last step
        returned (`reward`, `info`: null right after a reset).
      required: [env, model, episode, total_steps, step, time, diverged, bodies, target, muscles, reward, terminated, truncated, info]
      properties:
        env: { $ref: "#/components/schemas/EnvId" }
        model: { type: string }
        episode: { type: integer, description: "Episodes started (1 after creation, +1 per reset)." }
        total_steps: { type: integer, description: Steps since creation. }
        step: { type: integer, description: Steps in this episode. }
        time: { type: number }
        diverged: { type: boolean }
        bodies:
          type: array
          items:
            type: object
            required: [name, position, orientation]
            properties:
              name: { type: string }
              kind: { enum: [fixed, dynamic, kinematic] }
              position: { type: array, items: { type: number } }
              orientation: { type: array, items: { type: number }, description: "(w, x, y, z)." }
        target: { $ref: "#/components/schemas/StateSnapshot/properties/target" }
        muscles:
          type: array
          items:
            type: object
            properties:
              name: { type: string }
              group: { type: string }
              side: { enum: [left, right, center] }
              excitation: { type: number }
              activation: { type: number }
              force: { type: number }
              path: { type: array, items: { type: array, items: { type: number } } }
        reward: { type: [number, "null"] }
        terminated: { type: boolean }
        truncated: { type: boolean }
        info:
          oneOf:
            - $ref: "#/components/schemas/StepInfo"
            - type: "null"
    EventEnd:
      type: object
      description: The `end` event of `/envs/{id}/events`, the last one of the stream.
      required: [reason]
      properties:
        reason: { enum: [deleted, shutdown, error] }
        detail: { type: [string, "null"] }
    SetState:
      type: object
      required: [bodies]
      additionalProperties: false
      properties:
        bodies:
          type: array
          description: Dynamic bodies to set, by name; others keep their state.
          items: { $ref: "#/components/schemas/Body" }
        activations:
          type: array
          description: One per muscle, in [0, 1].
          items: { type: number }
    ModelSummary:
      type: object
      required: [name, default, description, bodies, muscles, groups, num_actions]
      properties:
        name: { type: string }
        default: { type: boolean }
        description: { type: string }
        bodies: { type: array, items: { type: string } }
        muscles: { type: array, items: { type: string } }
        groups: { type: array, items: { type: string } }
        num_actions:
          type: object
          description: Action-space size per action mode (`groups` and `spans` only where the model has groups).
          additionalProperties: { type: integer }
    ModelDetail:
      type: object
      required: [name, default, bodies, groups, muscles, num_actions, default_config, observation_space, action_space, action_names]
      properties:
        name: { type: string }
        default: { type: boolean }
        description: { type: string }
        attribution: { type: string }
        timestep: { type: number }
        bodies:
          type: array
          items:
            type: object
            properties:
              name: { type: string }
              kind: { enum: [fixed, dynamic, kinematic] }
              mass: { type: number }
        groups:
          type: array
          items:
            type: object
            properties:
              name: { type: string }
              description: { type: string }
              count: { type: integer }
              sides:
                type: object
                description: Fascicles per side (left, right, center).
                additionalProperties: { type: integer }
        muscles:
          type: array
          items:
            type: object
            properties:
              name: { type: string }
              group: { type: string }
              side: { enum: [left, right, center] }
              max_force: { type: number, description: "The model file's force, N (strength `myotorso`, force_scale 1)." }
        strength:
          type: object
          description: Maximum isometric force totals of each named strength (`config.strength`) at force_scale 1 (docs/model.md).
          properties:
            default: { enum: [paper, myotorso] }
            options:
              type: object
              additionalProperties:
                type: object
                properties:
                  total_n: { type: number }
                  groups_n: { type: object, additionalProperties: { type: number } }
        num_actions: { type: object, additionalProperties: { type: integer } }
        default_config: { $ref: "#/components/schemas/EnvConfig" }
        observation_space: { $ref: "#/components/schemas/BoxSpace" }
        action_space: { $ref: "#/components/schemas/BoxSpace" }
        action_names: { type: array, items: { type: string } }
