openapi: 3.1.0
info:
  title: radiant
  version: 1.0.0
  description: |
    A Monte Carlo rendering server: submit a JSON scene (or a bundled scene's
    name) with render settings, follow the job's progress and error estimate,
    fetch its latest progressive frame as PNG or EXR, or watch the frames live
    as a multipart stream (usable as `<img src>`) or as Server-Sent Events.

    A scene's `gltf` shapes name files by a path relative to the server's
    asset folder: upload them first with `PUT /v1/assets/{path}` (a .glb,
    or a .gltf with its buffers and images at the paths its URIs give),
    then submit the job.

    Every error is `{"error": {"code", "message", "path"}}`: `path` is the
    JSON pointer of the bad value when there is one. 4xx statuses are the
    client's mistakes, 5xx the server's.

    Access tokens are off on the default loopback address and on when the
    server listens on any other (`radiant serve --auth`, `--token`). Then
    every route but `/healthz`, `/openapi.yaml` and the dashboard's files
    needs `Authorization: Bearer TOKEN`, except that a job's read routes
    (and `/v1/events`) also take a read-only share token in `?token=`,
    minted by `POST /v1/jobs/{id}/share` (`POST /v1/events/share`), for
    `<img src>` and `EventSource`, which cannot send headers. A missing,
    wrong or expired token, or a share token of another job, is 401
    `unauthorized` with `WWW-Authenticate`; a share token used to write is
    403 `forbidden`.
  license:
    name: MIT OR Apache-2.0
servers:
  - url: http://127.0.0.1:8080
security:
  - bearer: []
tags:
  - name: jobs
  - name: streams
  - name: reports
    description: Speed against error, per job and across estimators.
  - name: assets
  - name: service
  - name: embedding
paths:
  /v1/jobs:
    post:
      tags: [jobs]
      operationId: createJob
      summary: Submit a render job
      description: |
        The scene is checked at once (JSON, shape, settings, scene, limits);
        a job that is accepted is queued and runs by priority (higher first),
        then by submission order.
      requestBody:
        required: true
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/JobRequest'
            examples:
              bundled:
                value:
                  scene: cornell-box
                  settings: {spp: 64, resolution: [256, 256]}
      responses:
        '401': {$ref: '#/components/responses/Unauthorized'}
        '201':
          description: The job, queued.
          headers:
            Location:
              description: The job's URL.
              schema: {type: string}
          content:
            application/json:
              schema: {$ref: '#/components/schemas/Job'}
          links:
            GetJob: {operationId: getJob, parameters: {id: '$response.body#/id'}}
            CancelJob: {operationId: cancelJob, parameters: {id: '$response.body#/id'}}
            GetImagePng: {operationId: getImagePng, parameters: {id: '$response.body#/id'}}
            GetImageExr: {operationId: getImageExr, parameters: {id: '$response.body#/id'}}
            GetJobReport: {operationId: getJobReport, parameters: {id: '$response.body#/id'}}
            GetJobReportSvg: {operationId: getJobReportSvg, parameters: {id: '$response.body#/id'}}
            ShareJob: {operationId: shareJob, parameters: {id: '$response.body#/id'}}
        '400': {$ref: '#/components/responses/BadRequest'}
        '413': {$ref: '#/components/responses/PayloadTooLarge'}
        '415': {$ref: '#/components/responses/UnsupportedMediaType'}
        '422': {$ref: '#/components/responses/Unprocessable'}
        '429': {$ref: '#/components/responses/QueueFull'}
        '503': {$ref: '#/components/responses/Unavailable'}
        '500': {$ref: '#/components/responses/Internal'}
        '403': {$ref: '#/components/responses/Forbidden'}
        '408': {$ref: '#/components/responses/Timeout'}
    get:
      tags: [jobs]
      operationId: listJobs
      summary: List jobs, newest first
      parameters:
        - name: status
          in: query
          required: false
          description: Only jobs in this state; empty or absent, every job.
          schema:
            anyOf:
              - $ref: '#/components/schemas/Status'
              - {type: string, enum: ['']}
        - name: limit
          in: query
          required: false
          schema: {type: integer, minimum: 1, maximum: 500, default: 50}
        - name: offset
          in: query
          required: false
          schema: {type: integer, minimum: 0, maximum: 9223372036854775807, default: 0}
      responses:
        '401': {$ref: '#/components/responses/Unauthorized'}
        '200':
          description: A page of jobs.
          content:
            application/json:
              schema: {$ref: '#/components/schemas/JobList'}
        '400': {$ref: '#/components/responses/BadRequest'}
        '500': {$ref: '#/components/responses/Internal'}
        '403': {$ref: '#/components/responses/Forbidden'}
  /v1/jobs/{id}:
    parameters:
      - $ref: '#/components/parameters/JobId'
    get:
      tags: [jobs]
      operationId: getJob
      summary: A job's status, progress, error estimate and warnings
      security: [{bearer: []}, {shareToken: []}]
      responses:
        '401': {$ref: '#/components/responses/Unauthorized'}
        '200':
          description: The job.
          content:
            application/json:
              schema: {$ref: '#/components/schemas/Job'}
        '404': {$ref: '#/components/responses/NotFound'}
        '500': {$ref: '#/components/responses/Internal'}
        '403': {$ref: '#/components/responses/Forbidden'}
        '400': {$ref: '#/components/responses/BadRequest'}
    delete:
      tags: [jobs]
      operationId: cancelJob
      summary: Cancel a queued or running job (200 once canceled, 409 if it had completed or failed)
      description: |
        One rule: 200 with the job when it is canceled afterwards — it was
        queued or running, or was already canceled (asking again changes
        nothing); 409 `not_cancelable` when it had ended otherwise
        (completed or failed, also when it finished before the cancel
        reached it); 202 while a running render has not stopped within 30 s.
        A running job stops at its next tile; the answer comes once it has
        stopped, and its last frame stays readable. A canceled job has no
        `eta_s`.
      responses:
        '401': {$ref: '#/components/responses/Unauthorized'}
        '403': {$ref: '#/components/responses/Forbidden'}
        '200':
          description: The job, canceled.
          content:
            application/json:
              schema: {$ref: '#/components/schemas/Job'}
        '404': {$ref: '#/components/responses/NotFound'}
        '409': {$ref: '#/components/responses/Conflict'}
        '500': {$ref: '#/components/responses/Internal'}
        '400': {$ref: '#/components/responses/BadRequest'}
        '503': {$ref: '#/components/responses/Unavailable'}
        '202':
          description: The cancel is under way; the running render has not stopped yet (the job as it is now).
          content:
            application/json:
              schema: {$ref: '#/components/schemas/Job'}
  /v1/jobs/{id}/image.png:
    parameters:
      - $ref: '#/components/parameters/JobId'
    get:
      tags: [jobs]
      operationId: getImagePng
      summary: The latest frame, tone-mapped to 8-bit sRGB
      security: [{bearer: []}, {shareToken: []}]
      responses:
        '401': {$ref: '#/components/responses/Unauthorized'}
        '200':
          description: PNG image.
          headers:
            X-Frame-Seq: {description: "The frame's number (while the job runs).", schema: {type: integer}}
            X-Frame-Spp: {description: "Samples per pixel in the frame (while the job runs).", schema: {type: integer}}
          content:
            image/png:
              schema: {type: string, contentMediaType: image/png}
        '404': {$ref: '#/components/responses/NotFound'}
        '500': {$ref: '#/components/responses/Internal'}
        '403': {$ref: '#/components/responses/Forbidden'}
        '400': {$ref: '#/components/responses/BadRequest'}
  /v1/jobs/{id}/image.exr:
    parameters:
      - $ref: '#/components/parameters/JobId'
    get:
      tags: [jobs]
      operationId: getImageExr
      summary: The latest frame, linear float32 OpenEXR
      security: [{bearer: []}, {shareToken: []}]
      responses:
        '401': {$ref: '#/components/responses/Unauthorized'}
        '200':
          description: EXR image.
          content:
            image/x-exr:
              schema: {type: string, contentMediaType: image/x-exr}
        '404': {$ref: '#/components/responses/NotFound'}
        '500': {$ref: '#/components/responses/Internal'}
        '403': {$ref: '#/components/responses/Forbidden'}
        '400': {$ref: '#/components/responses/BadRequest'}
  /v1/jobs/{id}/frames:
    parameters:
      - $ref: '#/components/parameters/JobId'
    get:
      tags: [streams]
      operationId: streamFrames
      summary: Live frames as a multipart/x-mixed-replace stream
      description: |
        Each part is one frame (PNG, or EXR with `format=exr`) followed at
        once by the next boundary, so `<img src=".../frames">` shows each
        frame as it arrives. Slow clients skip frames. The stream ends after
        the job's final frame, or when the server stops; for a finished job
        it holds the final image only.
      parameters:
        - name: format
          in: query
          required: false
          schema: {type: string, enum: [png, exr], default: png}
      security: [{bearer: []}, {shareToken: []}]
      responses:
        '401': {$ref: '#/components/responses/Unauthorized'}
        '200':
          description: The stream (boundary `radiant-frame`).
          content:
            multipart/x-mixed-replace:
              schema: {type: string}
        '400': {$ref: '#/components/responses/BadRequest'}
        '404': {$ref: '#/components/responses/NotFound'}
        '500': {$ref: '#/components/responses/Internal'}
        '403': {$ref: '#/components/responses/Forbidden'}
  /v1/jobs/{id}/events:
    parameters:
      - $ref: '#/components/parameters/JobId'
    get:
      tags: [streams]
      operationId: streamEvents
      summary: Server-Sent Events with progress and frame notices
      description: |
        Events: `status` (the whole Job, first and on each change of state),
        `progress` (a ProgressEvent after each pass of samples), `frame` (a
        FrameEvent for each new frame). The last event is the `status` of
        the finished job; then the stream ends.
      security: [{bearer: []}, {shareToken: []}]
      responses:
        '401': {$ref: '#/components/responses/Unauthorized'}
        '200':
          description: 'The event stream (sent with `X-Accel-Buffering: no`).'
          content:
            text/event-stream:
              schema:
                type: string
                description: |
                  Server-Sent Events, `event: NAME` then `data: JSON` per
                  event: `status` carries a Job, `progress` a
                  ProgressEvent, `frame` a FrameEvent (schemas below).
        '404': {$ref: '#/components/responses/NotFound'}
        '500': {$ref: '#/components/responses/Internal'}
        '403': {$ref: '#/components/responses/Forbidden'}
        '400': {$ref: '#/components/responses/BadRequest'}
  /v1/jobs/{id}/report:
    parameters:
      - $ref: '#/components/parameters/JobId'
    get:
      tags: [reports]
      operationId: getJobReport
      summary: The job's convergence series (error against time, after every pass)
      description: |
        A point after each pass once render time has grown by 2% (so a long
        job keeps a few hundred points), and one for the last pass. Each
        point has the error the render estimates for itself from the
        per-pixel variance (MSE and relative MSE) and, when the job names a
        `reference`, the true RMSE, relative MSE and mean absolute error
        against it. Efficiency is 1 / (relMSE · seconds), by the true relMSE
        when there is a reference (`efficiency_basis`). Seconds exclude the
        time the server spent measuring (`overhead_s`). While the job runs
        the series grows; a queued job has no points yet.
      security: [{bearer: []}, {shareToken: []}]
      responses:
        '401': {$ref: '#/components/responses/Unauthorized'}
        '200':
          description: The report.
          content:
            application/json:
              schema: {$ref: '#/components/schemas/JobReport'}
        '404': {$ref: '#/components/responses/NotFound'}
        '500': {$ref: '#/components/responses/Internal'}
        '403': {$ref: '#/components/responses/Forbidden'}
        '400': {$ref: '#/components/responses/BadRequest'}
  /v1/jobs/{id}/report.svg:
    parameters:
      - $ref: '#/components/parameters/JobId'
    get:
      tags: [reports]
      operationId: getJobReportSvg
      summary: The report as a log-log plot of RMSE against render time
      description: |
        The true RMSE when the job has a reference, else the estimated one;
        a 1/√t line is drawn for comparison. "no data" before the first pass.
      security: [{bearer: []}, {shareToken: []}]
      responses:
        '401': {$ref: '#/components/responses/Unauthorized'}
        '200':
          description: An SVG image.
          content:
            image/svg+xml:
              schema: {type: string}
        '404': {$ref: '#/components/responses/NotFound'}
        '500': {$ref: '#/components/responses/Internal'}
        '403': {$ref: '#/components/responses/Forbidden'}
        '400': {$ref: '#/components/responses/BadRequest'}
  /v1/references:
    get:
      tags: [reports]
      operationId: listReferences
      summary: "The bundled reference images (usable as {\"bundled\": name})"
      responses:
        '401': {$ref: '#/components/responses/Unauthorized'}
        '200':
          description: The bundled references.
          content:
            application/json:
              schema: {$ref: '#/components/schemas/ReferenceList'}
        '403': {$ref: '#/components/responses/Forbidden'}
    post:
      tags: [reports]
      operationId: uploadReference
      summary: Upload a reference image (a linear RGB OpenEXR)
      description: |
        The body is the EXR file itself. The answer's `use_as` is what to put
        in a job's or a comparison's `reference`.
      requestBody:
        required: true
        content:
          image/x-exr:
            schema: {type: string, format: binary}
          application/octet-stream:
            schema: {type: string, format: binary}
      responses:
        '401': {$ref: '#/components/responses/Unauthorized'}
        '201':
          description: Stored.
          headers:
            Location:
              description: The reference's URL.
              schema: {type: string}
          content:
            application/json:
              schema: {$ref: '#/components/schemas/UploadedReference'}
          links:
            GetReference: {operationId: getReference, parameters: {id: '$response.body#/id'}}
        '400': {$ref: '#/components/responses/BadRequest'}
        '413': {$ref: '#/components/responses/PayloadTooLarge'}
        '415': {$ref: '#/components/responses/UnsupportedMediaType'}
        '422': {$ref: '#/components/responses/Unprocessable'}
        '500': {$ref: '#/components/responses/Internal'}
        '403': {$ref: '#/components/responses/Forbidden'}
        '408': {$ref: '#/components/responses/Timeout'}
        '503': {$ref: '#/components/responses/Unavailable'}
  /v1/references/{id}:
    parameters:
      - name: id
        in: path
        required: true
        description: The uploaded reference's id (a UUID).
        schema: {type: string, format: uuid}
    get:
      tags: [reports]
      operationId: getReference
      summary: An uploaded reference image, as it was uploaded
      responses:
        '401': {$ref: '#/components/responses/Unauthorized'}
        '200':
          description: The EXR.
          content:
            image/x-exr:
              schema: {type: string, format: binary}
        '404': {$ref: '#/components/responses/NotFound'}
        '500': {$ref: '#/components/responses/Internal'}
        '403': {$ref: '#/components/responses/Forbidden'}
        '400': {$ref: '#/components/responses/BadRequest'}
  /v1/comparisons:
    post:
      tags: [reports]
      operationId: createComparison
      summary: Compare strategies × samplers on one scene under the same budget
      description: |
        `radiant compare` over HTTP. One job is queued per combination, with
        the request's scene and settings, its strategy and sampler, and the
        same reference; `settings.spp` and/or `settings.time_limit_s` are
        each combination's budget. Without a `reference`, a reference job
        (MIS + Sobol, `reference_spp` samples, its own seed) is queued first
        and the others wait for it. Strategies that cannot reach the scene's
        point lights, and samplers that need a sample count when the budget
        is a time only, are left out and listed in `skipped`. The jobs are
        ordinary jobs: follow, stream or cancel them at their own URLs.
      requestBody:
        required: true
        content:
          application/json:
            schema: {$ref: '#/components/schemas/ComparisonRequest'}
            examples:
              small-light:
                value:
                  scene: small-light
                  settings: {spp: null, time_limit_s: 2, max_depth: 1}
                  strategies: [cosine, light, mis]
                  samplers: [independent, sobol]
      responses:
        '401': {$ref: '#/components/responses/Unauthorized'}
        '201':
          description: The comparison, queued.
          headers:
            Location:
              description: The comparison's URL.
              schema: {type: string}
          content:
            application/json:
              schema: {$ref: '#/components/schemas/Comparison'}
          links:
            GetComparison: {operationId: getComparison, parameters: {id: '$response.body#/id'}}
            GetComparisonSvg: {operationId: getComparisonSvg, parameters: {id: '$response.body#/id'}}
        '400': {$ref: '#/components/responses/BadRequest'}
        '413': {$ref: '#/components/responses/PayloadTooLarge'}
        '415': {$ref: '#/components/responses/UnsupportedMediaType'}
        '422': {$ref: '#/components/responses/Unprocessable'}
        '429': {$ref: '#/components/responses/QueueFull'}
        '503': {$ref: '#/components/responses/Unavailable'}
        '500': {$ref: '#/components/responses/Internal'}
        '403': {$ref: '#/components/responses/Forbidden'}
        '408': {$ref: '#/components/responses/Timeout'}
  /v1/comparisons/{id}:
    parameters:
      - $ref: '#/components/parameters/ComparisonId'
    get:
      tags: [reports]
      operationId: getComparison
      summary: The comparison's jobs and its table, most efficient first
      responses:
        '401': {$ref: '#/components/responses/Unauthorized'}
        '200':
          description: The comparison.
          content:
            application/json:
              schema: {$ref: '#/components/schemas/Comparison'}
        '404': {$ref: '#/components/responses/NotFound'}
        '500': {$ref: '#/components/responses/Internal'}
        '403': {$ref: '#/components/responses/Forbidden'}
        '400': {$ref: '#/components/responses/BadRequest'}
  /v1/comparisons/{id}/report.svg:
    parameters:
      - $ref: '#/components/parameters/ComparisonId'
    get:
      tags: [reports]
      operationId: getComparisonSvg
      summary: RMSE against render time for every combination (log-log)
      responses:
        '401': {$ref: '#/components/responses/Unauthorized'}
        '200':
          description: An SVG image.
          content:
            image/svg+xml:
              schema: {type: string}
        '404': {$ref: '#/components/responses/NotFound'}
        '500': {$ref: '#/components/responses/Internal'}
        '403': {$ref: '#/components/responses/Forbidden'}
        '400': {$ref: '#/components/responses/BadRequest'}
  /v1/assets:
    get:
      tags: [assets]
      operationId: listAssets
      summary: The uploaded asset files
      responses:
        '200':
          description: Every file in the asset folder, by path.
          content:
            application/json:
              schema: {$ref: '#/components/schemas/AssetList'}
        '401': {$ref: '#/components/responses/Unauthorized'}
        '500': {$ref: '#/components/responses/Internal'}
        '403': {$ref: '#/components/responses/Forbidden'}
  /v1/assets/{path}:
    parameters:
      - name: path
        in: path
        required: true
        description: |
          Where the file goes, relative to the asset folder, with `/` between
          folders (`models/duck.glb`); a scene's `gltf` shape names it by the
          same path. Absolute paths, `..`, empty parts, backslashes and URI
          schemes (`file:`) are refused.
        schema: {type: string, examples: [models/duck.glb]}
    put:
      tags: [assets]
      operationId: putAsset
      summary: Upload a file a scene refers to (a glTF model, its buffer or image)
      description: |
        The body is the file's bytes, whatever its content type (e.g.
        `model/gltf-binary`, `model/gltf+json`, `application/octet-stream`,
        `image/png`), at most the server's `--max-asset-bytes` (64 MiB by
        default). It is stored whole before it is visible, so a job never
        reads half an upload; an existing file at the path is replaced.
        The file is checked when a job names it (`POST /v1/jobs`): a .gltf
        whose buffer or image URI leaves the asset folder, a missing file
        or an unsupported required glTF extension is then a 422.
      requestBody:
        required: true
        content:
          application/octet-stream:
            schema: {type: string, contentMediaType: application/octet-stream, minLength: 1, description: 'The file; an empty body is refused (400 invalid_body).'}
      responses:
        '201':
          description: Stored, new.
          content:
            application/json:
              schema: {$ref: '#/components/schemas/Asset'}
        '200':
          description: Stored, replacing the file that was there.
          content:
            application/json:
              schema: {$ref: '#/components/schemas/Asset'}
        '400': {$ref: '#/components/responses/BadRequest'}
        '401': {$ref: '#/components/responses/Unauthorized'}
        '409':
          description: 'A folder of the path is a file, or the path is a folder (`asset_conflict`).'
          content:
            application/json:
              schema: {$ref: '#/components/schemas/Error'}
        '413': {$ref: '#/components/responses/PayloadTooLarge'}
        '422':
          description: 'The path is refused (`invalid_asset_path`); the message says why.'
          content:
            application/json:
              schema: {$ref: '#/components/schemas/Error'}
        '500': {$ref: '#/components/responses/Internal'}
        '403': {$ref: '#/components/responses/Forbidden'}
        '408': {$ref: '#/components/responses/Timeout'}
        '503': {$ref: '#/components/responses/Unavailable'}
  /v1/scenes:
    get:
      tags: [service]
      operationId: listScenes
      summary: The bundled scenes (usable by name as a job's scene)
      responses:
        '401': {$ref: '#/components/responses/Unauthorized'}
        '200':
          description: The scenes.
          content:
            application/json:
              schema: {$ref: '#/components/schemas/SceneList'}
        '403': {$ref: '#/components/responses/Forbidden'}
  /healthz:
    get:
      tags: [service]
      operationId: health
      summary: Liveness, and whether the store takes writes
      security: []
      responses:
        '200':
          description: Serving.
          content:
            application/json:
              schema: {$ref: '#/components/schemas/Health'}
        '503':
          description: |
            Shutting down (`stopping`), or the data folder or the job
            database cannot be written (`store_unwritable`: read-only, full;
            `error` says which). Checked by writing, syncing and removing a
            small file in the data folder and its jobs folder, and one row
            in the database.
          content:
            application/json:
              schema: {$ref: '#/components/schemas/Health'}
  /metrics:
    get:
      tags: [service]
      operationId: metrics
      summary: Prometheus metrics
      description: |
        `radiant_jobs{state}`, `radiant_queue_length`,
        `radiant_samples_per_second`, `radiant_stream_clients`,
        `radiant_samples_total`, `radiant_frames_published_total`,
        `radiant_frames_served_total`, `radiant_jobs_submitted_total`,
        `radiant_jobs_rejected_total`.
      responses:
        '401': {$ref: '#/components/responses/Unauthorized'}
        '200':
          description: Prometheus text format 0.0.4.
          content:
            text/plain:
              schema: {type: string}
        '500': {$ref: '#/components/responses/Internal'}
        '403': {$ref: '#/components/responses/Forbidden'}
  /openapi.yaml:
    get:
      tags: [service]
      operationId: openapi
      summary: This document
      security: []
      responses:
        '200':
          description: OpenAPI 3.1 YAML.
          content:
            application/yaml:
              schema: {type: string}
  /v1/events:
    get:
      tags: [streams, embedding]
      operationId: streamAllEvents
      summary: Server-Sent Events of every job, over one connection
      description: |
        For dashboards: a browser opens at most six connections per host over
        HTTP/1.1, so one stream follows every job. First a `snapshot` event
        (a Snapshot: the unfinished jobs), then `status` (the whole Job, on
        each job's submission and change of state) and `progress` (a
        ProgressEvent, at most every 100 ms per job) for every job. A client
        too slow to keep up gets `lagged` (`{"missed": N}`) and should fetch
        `GET /v1/jobs` again. The stream stays open until the client leaves
        or the server stops.
      security: [{bearer: []}, {shareToken: []}]
      responses:
        '200':
          description: 'The event stream (sent with `X-Accel-Buffering: no`).'
          content:
            text/event-stream:
              schema:
                type: string
                description: |
                  Server-Sent Events, `event: NAME` then `data: JSON` per
                  event: `snapshot` carries a Snapshot, `status` a Job,
                  `progress` a ProgressEvent, `lagged` `{"missed": N}`.
        '401': {$ref: '#/components/responses/Unauthorized'}
        '403': {$ref: '#/components/responses/Forbidden'}
  /v1/events/share:
    post:
      tags: [embedding]
      operationId: shareEvents
      summary: A read-only, expiring URL of GET /v1/events
      description: For `EventSource`, which cannot send an Authorization header.
      requestBody:
        required: false
        content:
          application/json:
            schema: {$ref: '#/components/schemas/ShareRequest'}
      responses:
        '200':
          description: The share URL.
          content:
            application/json:
              schema: {$ref: '#/components/schemas/EventsShare'}
        '400': {$ref: '#/components/responses/BadRequest'}
        '401': {$ref: '#/components/responses/Unauthorized'}
        '403': {$ref: '#/components/responses/Forbidden'}
        '422': {$ref: '#/components/responses/Unprocessable'}
        '408': {$ref: '#/components/responses/Timeout'}
        '415': {$ref: '#/components/responses/UnsupportedMediaType'}
  /v1/jobs/{id}/share:
    parameters:
      - $ref: '#/components/parameters/JobId'
    post:
      tags: [embedding]
      operationId: shareJob
      summary: Read-only, expiring URLs of one job's images and streams
      description: |
        The token (HMAC-SHA256 over the job id, the scope `read` and the
        expiry, keyed from the server's access token) opens every GET under
        `/v1/jobs/{id}` and nothing else: not another job, not a write. The
        URLs are relative to the server. Tokens stay valid across restarts
        with the same access token; changing the token revokes them all.
      requestBody:
        required: false
        content:
          application/json:
            schema: {$ref: '#/components/schemas/ShareRequest'}
      responses:
        '200':
          description: The share URLs.
          content:
            application/json:
              schema: {$ref: '#/components/schemas/JobShare'}
        '400': {$ref: '#/components/responses/BadRequest'}
        '401': {$ref: '#/components/responses/Unauthorized'}
        '403': {$ref: '#/components/responses/Forbidden'}
        '404': {$ref: '#/components/responses/NotFound'}
        '422': {$ref: '#/components/responses/Unprocessable'}
        '408': {$ref: '#/components/responses/Timeout'}
        '415': {$ref: '#/components/responses/UnsupportedMediaType'}
  /:
    get:
      tags: [embedding]
      operationId: dashboard
      summary: The dashboard (HTML)
      security: []
      responses:
        '200':
          description: The page; its script and style are /dashboard.js and /dashboard.css.
          content:
            text/html:
              schema: {type: string}
  /dashboard.js:
    get:
      tags: [embedding]
      operationId: dashboardScript
      summary: The dashboard's script
      security: []
      responses:
        '200':
          description: JavaScript.
          content:
            text/javascript:
              schema: {type: string}
  /dashboard.css:
    get:
      tags: [embedding]
      operationId: dashboardStyle
      summary: The dashboard's style sheet
      security: []
      responses:
        '200':
          description: CSS.
          content:
            text/css:
              schema: {type: string}
components:
  securitySchemes:
    bearer:
      type: http
      scheme: bearer
      description: The server's access token (`--token`, `RADIANT_TOKEN`, or printed once on start when generated).
    shareToken:
      type: apiKey
      in: query
      name: token
      description: A read-only share token from POST /v1/jobs/{id}/share or POST /v1/events/share.
  parameters:
    JobId:
      name: id
      in: path
      required: true
      description: The job's id (a UUID).
      schema: {type: string, format: uuid}
    ComparisonId:
      name: id
      in: path
      required: true
      description: The comparison's id (a UUID).
      schema: {type: string, format: uuid}
  responses:
    BadRequest:
      description: 'Unreadable request: malformed JSON (`malformed_json`), a bad query (`invalid_query`), a path that cannot be decoded (`invalid_path`, e.g. a bad %-escape), an empty or cut-off body (`invalid_body`).'
      content:
        application/json:
          schema: {$ref: '#/components/schemas/Error'}
    Unauthorized:
      description: 'No token, a wrong or expired one, or a share token of another job or route (`unauthorized`).'
      headers:
        WWW-Authenticate:
          description: '`Bearer realm="radiant"`, with `error="invalid_token"` for a token that was refused.'
          schema: {type: string}
      content:
        application/json:
          schema: {$ref: '#/components/schemas/Error'}
    Forbidden:
      description: |
        A read-only share token used for a write (`forbidden`, with
        `WWW-Authenticate`); on a loopback server without tokens, a `Host`
        that is not a loopback name or address nor an `--allowed-host`
        (`host_not_allowed`, against DNS rebinding); a request that changes
        something from a web page of an origin `--cors-origin` does not
        allow (`cross_origin`).
      headers:
        WWW-Authenticate:
          description: '`Bearer realm="radiant", error="insufficient_scope"` (with `forbidden`).'
          schema: {type: string}
      content:
        application/json:
          schema: {$ref: '#/components/schemas/Error'}
    NotFound:
      description: 'No such job (`job_not_found`), no frame yet (`no_image`) or no such route (`not_found`).'
      content:
        application/json:
          schema: {$ref: '#/components/schemas/Error'}
    Timeout:
      description: 'The body was not sent within the server''s `--body-timeout-s` (`request_timeout`).'
      content:
        application/json:
          schema: {$ref: '#/components/schemas/Error'}
    Conflict:
      description: 'The job completed or failed and cannot be canceled (`not_cancelable`).'
      content:
        application/json:
          schema: {$ref: '#/components/schemas/Error'}
    PayloadTooLarge:
      description: 'The body is over the server''s limit (`payload_too_large`).'
      content:
        application/json:
          schema: {$ref: '#/components/schemas/Error'}
    UnsupportedMediaType:
      description: 'The body is not declared JSON: `Content-Type: application/json` is required (`unsupported_media_type`).'
      content:
        application/json:
          schema: {$ref: '#/components/schemas/Error'}
    Unprocessable:
      description: |
        Readable but wrong, with the JSON pointer of the bad value in `path`:
        `invalid_request` (unknown or missing keys, a key given twice in
        one object, a body that is not an object, bad priority),
        `invalid_settings`, `invalid_scene` (also a `gltf` file that is
        missing, malformed, or refers outside the asset folder),
        `unknown_scene`, `unsupported_scene` (e.g. a glTF file requiring an
        extension this server lacks, named in the message),
        `limit_exceeded` (resolution, spp, time limit, triangles over the
        server's limits).
      content:
        application/json:
          schema: {$ref: '#/components/schemas/Error'}
    QueueFull:
      description: 'The queue is full (`queue_full`); retry after the Retry-After seconds.'
      headers:
        Retry-After:
          schema: {type: integer}
      content:
        application/json:
          schema: {$ref: '#/components/schemas/Error'}
    Unavailable:
      description: 'The server is shutting down (`shutting_down`), or cannot write its data folder now (`storage_unavailable`, with `Retry-After`).'
      content:
        application/json:
          schema: {$ref: '#/components/schemas/Error'}
    Internal:
      description: 'A fault of the server (`internal`); the message is generic, the cause is logged.'
      content:
        application/json:
          schema: {$ref: '#/components/schemas/Error'}
  schemas:
    Error:
      type: object
      additionalProperties: false
      required: [error]
      properties:
        error:
          type: object
          additionalProperties: false
          required: [code, message]
          properties:
            code: {type: string, examples: [invalid_scene]}
            message: {type: string}
            path:
              type: string
              description: JSON pointer of the bad value in the request.
              examples: [/scene/shapes/3/radius]
    Status:
      type: string
      enum: [queued, running, completed, failed, canceled]
    Strategy:
      type: string
      enum: [uniform, cosine, bsdf, light, mis]
    Sampler:
      type: string
      enum: [independent, stratified, halton, hammersley, sobol]
    ControlVariate:
      type: string
      enum: [none, direct]
      default: none
      description: |
        `direct`: at Lambertian points the unshadowed direct light of the
        scene's quads, triangles, emitting meshes of up to 64 triangles and
        spheres wholly above the horizon is added in closed form
        (ρ/π · Le · its projected solid angle, Lambert's formula for
        polygons), and light sampling estimates only what occluders take
        from it, (V − 1)·Le·G/p. Unbiased; no noise where nothing occludes
        the light. Needs strategy light or mis; other lights and other
        materials are sampled as without it.
    Settings:
      type: object
      additionalProperties: false
      properties:
        spp:
          type: [integer, 'null']
          minimum: 1
          default: 64
          description: Samples per pixel (a cap with target_error); null renders until time_limit_s or target_error.
        time_limit_s:
          type: [number, 'null']
          exclusiveMinimum: 0
          default: null
        max_depth: {type: integer, minimum: 0, maximum: 1024, default: 8}
        rr_depth: {type: [integer, 'null'], minimum: 0, default: 5}
        strategy: {$ref: '#/components/schemas/Strategy'}
        sampler: {$ref: '#/components/schemas/Sampler'}
        control_variate: {$ref: '#/components/schemas/ControlVariate'}
        seed: {type: integer, minimum: 0, default: 0}
        resolution:
          type: [array, 'null']
          items: {type: integer, minimum: 1}
          minItems: 2
          maxItems: 2
          description: '[width, height], overriding the camera''s.'
        target_error:
          type: [number, 'null']
          exclusiveMinimum: 0
          maximum: 1
          default: null
          description: |
            Stop when the image's estimated relative RMSE reaches this (e.g.
            0.01): √relMSE, relMSE the mean over pixels and channels of
            var / (mean² + 0.01), var the variance of each pixel's mean
            estimated from its own samples: their sample variance over n
            with the independent sampler; with any other, the spread of
            two independently scrambled halves of them (the job then
            samples that way, so the estimate is honest for QMC). spp and
            time_limit_s stay caps; progress.target_met says whether it
            was reached.
        adaptive:
          type: boolean
          default: false
          description: |
            After 4 samples of every pixel, give each chunk of 128 pixels
            samples in proportion to its share of the image's error, so the
            image reaches target_error with fewer samples. Needs target_error.
    Scene:
      type: object
      description: |
        A scene, JSON version 1 (see the contract); validated by the server.
        `camera` may be left out when a `gltf` shape's file has a camera:
        the first one found is used, at the settings' (or default)
        resolution. `gltf` files and environment maps are read from the
        asset folder (see `PUT /v1/assets/{path}`).
      properties:
        camera: {type: object}
        materials: {type: object}
        shapes: {type: array, items: {type: object}}
        lights: {type: array, items: {$ref: '#/components/schemas/Light'}}
    Color:
      description: Linear RGB, or one number for grey; finite and ≥ 0.
      oneOf:
        - {type: number, minimum: 0}
        - {type: array, items: {type: number, minimum: 0}, minItems: 3, maxItems: 3}
    Light:
      description: A light of `lights`; area lights are shapes with `emission`.
      oneOf:
        - $ref: '#/components/schemas/PointLight'
        - $ref: '#/components/schemas/EnvironmentLight'
        - $ref: '#/components/schemas/EnvironmentMapLight'
    PointLight:
      type: object
      additionalProperties: false
      required: [type, position, intensity]
      properties:
        type: {const: point}
        position: {type: array, items: {type: number}, minItems: 3, maxItems: 3}
        intensity: {$ref: '#/components/schemas/Color', description: 'W/sr.'}
    EnvironmentLight:
      type: object
      description: Constant radiance from every direction that escapes the scene. At most one environment per scene.
      additionalProperties: false
      required: [type, radiance]
      properties:
        type: {const: environment}
        radiance: {$ref: '#/components/schemas/Color'}
    EnvironmentMapLight:
      type: object
      description: |
        An equirectangular (latitude–longitude) HDR map of the light from
        every direction that escapes the scene, +Y up: the image's top row
        looks straight up, its left edge (u = 0) along −Z, u = ¼ along
        +X, u = ½ along +Z (Mitsuba 3's `envmap` convention); each texel's
        radiance is constant over it. Sampled by luminance × solid angle
        under `light` and `mis`. `radiance` and `file` are exclusive; at
        most one environment per scene. A missing, unreadable or oversized
        map (over 16384 × 8192 texels) is a 422 at submission, with the
        pointer of `file`.
      additionalProperties: false
      required: [type, file]
      properties:
        type: {const: environment}
        file:
          type: string
          description: |
            An `.exr` (half or float) or Radiance `.hdr` file of linear RGB,
            relative to the asset folder (bundled scenes: their bundled
            files, e.g. `models/sky.exr`); never outside it.
          examples: [models/sky.exr]
        scale: {type: number, minimum: 0, default: 1, description: 'Multiplies the map.'}
        transform:
          type: array
          description: |
            A rotation from the map's frame to the world, as for shapes: 16
            numbers (row-major 4×4) or a list of `rotate` steps. A scale, a
            shear, a mirror or a translation is refused.
    JobRequest:
      type: object
      additionalProperties: false
      required: [scene]
      properties:
        scene:
          oneOf:
            - $ref: '#/components/schemas/Scene'
            - type: string
              description: The name of a bundled scene (GET /v1/scenes).
              examples: [cornell-box]
        settings:
          oneOf:
            - $ref: '#/components/schemas/Settings'
            - {type: 'null', description: 'The defaults.'}
        priority: {type: [integer, 'null'], minimum: -1000, maximum: 1000, default: 0}
        reference:
          oneOf:
            - $ref: '#/components/schemas/Reference'
            - {type: 'null', description: 'No reference (the error is only estimated).'}
    Reference:
      description: |
        What the job's true error is measured against (its report then has
        the true RMSE, relMSE and MAE). The image must have the render's
        resolution. A job named as a reference must complete: this job waits
        in the queue until it has ended, and fails with
        `reference_unavailable` if it did not complete.
      oneOf:
        - type: object
          additionalProperties: false
          required: [job]
          properties:
            job: {type: string, format: uuid, description: Another job's final image.}
        - type: object
          additionalProperties: false
          required: [bundled]
          properties:
            bundled: {type: string, description: A bundled reference (GET /v1/references)., examples: [cornell-box]}
        - type: object
          additionalProperties: false
          required: [upload]
          properties:
            upload: {type: string, format: uuid, description: An EXR uploaded with POST /v1/references.}
    TrueError:
      type: object
      additionalProperties: false
      required: [rmse, rel_mse, mae]
      properties:
        rmse: {type: number}
        rel_mse: {type: number, description: 'Mean of (x − ref)² / (ref² + 0.01).'}
        mae: {type: number}
    SeriesPoint:
      type: object
      additionalProperties: false
      required: [seconds, spp, samples_per_s, est_mse, est_rel_mse, efficiency]
      properties:
        seconds: {type: number, description: Render time so far, without the measuring overhead.}
        spp: {type: integer, minimum: 0}
        samples_per_s: {type: number}
        est_mse: {type: [number, 'null'], description: MSE estimated from the per-pixel variance of the mean (null below 2 spp).}
        est_rel_mse: {type: [number, 'null']}
        true_error: {$ref: '#/components/schemas/TrueError'}
        efficiency: {type: [number, 'null'], description: '1 / (relMSE · seconds).'}
    JobReport:
      type: object
      additionalProperties: false
      required: [job, status, reference, strategy, sampler, control_variate, efficiency_basis, points, overhead_s]
      properties:
        job: {type: string, format: uuid}
        status: {$ref: '#/components/schemas/Status'}
        reference:
          oneOf:
            - {$ref: '#/components/schemas/Reference'}
            - type: 'null'
        strategy: {$ref: '#/components/schemas/Strategy'}
        sampler: {$ref: '#/components/schemas/Sampler'}
        control_variate: {$ref: '#/components/schemas/ControlVariate'}
        efficiency_basis: {type: string, enum: [true_rel_mse, estimated_rel_mse]}
        points: {type: array, items: {$ref: '#/components/schemas/SeriesPoint'}}
        overhead_s: {type: number, minimum: 0}
    ReferenceList:
      type: object
      additionalProperties: false
      required: [bundled]
      properties:
        bundled:
          type: array
          items:
            type: object
            additionalProperties: false
            required: [name, resolution, max_depth, about]
            properties:
              name: {type: string}
              resolution: {type: array, items: {type: integer}, minItems: 2, maxItems: 2}
              max_depth: {type: integer, description: The max_depth it holds for.}
              about: {type: string}
    UploadedReference:
      type: object
      additionalProperties: false
      required: [id, resolution, use_as, links]
      properties:
        id: {type: string, format: uuid}
        resolution: {type: array, items: {type: integer}, minItems: 2, maxItems: 2}
        use_as: {$ref: '#/components/schemas/Reference'}
        links:
          type: object
          additionalProperties: false
          required: [self]
          properties:
            self: {type: string}
    ComparisonRequest:
      type: object
      additionalProperties: false
      required: [scene]
      properties:
        scene:
          oneOf:
            - $ref: '#/components/schemas/Scene'
            - type: string
              description: The name of a bundled scene.
        settings:
          description: 'Shared by every combination; spp and/or time_limit_s is the budget (null: the defaults).'
          oneOf:
            - $ref: '#/components/schemas/Settings'
            - type: 'null'
        priority: {type: [integer, 'null'], minimum: -1000, maximum: 1000, default: 0}
        strategies:
          type: array
          items: {$ref: '#/components/schemas/Strategy'}
          description: Default every strategy that can reach the scene's lights.
        samplers:
          type: array
          items: {$ref: '#/components/schemas/Sampler'}
          description: Default all five.
        reference:
          oneOf:
            - $ref: '#/components/schemas/Reference'
            - {type: 'null', description: 'Render a reference job first.'}
        reference_spp:
          type: [integer, 'null']
          minimum: 1
          default: 4096
          description: Samples per pixel of the reference job rendered when no reference is named.
    ComparisonRow:
      type: object
      additionalProperties: false
      required: [strategy, sampler, control_variate, spp, seconds, samples_per_s, rmse, rel_mse, mae, est_rmse, efficiency, relative]
      properties:
        strategy: {$ref: '#/components/schemas/Strategy'}
        sampler: {$ref: '#/components/schemas/Sampler'}
        control_variate: {$ref: '#/components/schemas/ControlVariate'}
        spp: {type: integer}
        seconds: {type: number}
        samples_per_s: {type: number}
        rmse: {type: number}
        rel_mse: {type: number}
        mae: {type: number}
        est_rmse: {type: [number, 'null'], description: Estimated from the per-pixel variance (assumes independent samples).}
        efficiency: {type: [number, 'null'], description: '1 / (relMSE · seconds).'}
        relative: {type: [number, 'null'], description: Efficiency divided by the best one.}
        note: {type: string}
    Comparison:
      type: object
      additionalProperties: false
      required: [id, created_at, status, scene, settings, reference, reference_job, skipped, jobs, rows, links]
      properties:
        id: {type: string, format: uuid}
        created_at: {type: string, format: date-time}
        status:
          $ref: '#/components/schemas/Status'
          description: queued until a job starts, running until all have ended, then completed if every job completed, else failed or canceled.
        scene: {type: [string, 'null']}
        settings: {$ref: '#/components/schemas/Settings'}
        reference: {$ref: '#/components/schemas/Reference'}
        reference_job: {type: [string, 'null'], format: uuid}
        skipped: {type: array, items: {type: string}}
        jobs:
          type: array
          items:
            type: object
            additionalProperties: false
            required: [strategy, sampler, job, status, spp]
            properties:
              strategy: {$ref: '#/components/schemas/Strategy'}
              sampler: {$ref: '#/components/schemas/Sampler'}
              job: {type: string, format: uuid}
              status: {$ref: '#/components/schemas/Status'}
              spp: {type: integer}
        rows:
          type: array
          items: {$ref: '#/components/schemas/ComparisonRow'}
          description: The completed combinations, most efficient first.
        links:
          type: object
          additionalProperties: false
          required: [self, report_svg]
          properties:
            self: {type: string}
            report_svg: {type: string}
    Progress:
      type: object
      additionalProperties: false
      required: [spp, spp_target, fraction, elapsed_s, eta_s, samples_per_s, passes, paths, rays, nan_samples]
      properties:
        spp: {type: integer, minimum: 0}
        spp_target: {type: [integer, 'null']}
        fraction: {type: number, minimum: 0, maximum: 1}
        elapsed_s: {type: number, minimum: 0}
        eta_s: {type: [number, 'null'], minimum: 0}
        samples_per_s: {type: number, minimum: 0}
        passes: {type: integer, minimum: 0}
        paths: {type: integer, minimum: 0}
        rays: {type: integer, minimum: 0}
        nan_samples:
          type: integer
          minimum: 0
          description: Samples whose radiance was NaN or infinite, dropped from the image and counted here.
        mean_spp:
          type: number
          minimum: 0
          description: Samples per pixel on average (above spp, the count every pixel has, under adaptive sampling).
        target_error:
          type: [number, 'null']
          description: The job's target relative RMSE (settings.target_error).
        error:
          type: [number, 'null']
          minimum: 0
          description: 'The estimated relative RMSE at the last check against the target: error now → target_error (null without a target).'
        target_met:
          type: [boolean, 'null']
          description: Whether the estimated error has reached the target (null without one).
    ErrorEstimate:
      type: [object, 'null']
      description: The image's error estimated from its own per-pixel variance (null below 2 spp).
      additionalProperties: false
      required: [mse, rmse, rel_mse]
      properties:
        mse: {type: number}
        rmse: {type: number}
        rel_mse: {type: number}
    Job:
      type: object
      additionalProperties: false
      required: [id, status, priority, scene, resolution, settings, created_at, started_at,
                 finished_at, progress, error_estimate, warnings, error, frames, attempts,
                 has_image, reference, links]
      properties:
        id: {type: string, format: uuid}
        status: {$ref: '#/components/schemas/Status'}
        priority: {type: integer}
        scene:
          type: [string, 'null']
          description: The bundled scene's name; null for an inline scene.
        resolution:
          type: array
          items: {type: integer, minimum: 1}
          minItems: 2
          maxItems: 2
        settings: {$ref: '#/components/schemas/Settings'}
        created_at: {type: string, format: date-time}
        started_at: {type: [string, 'null'], format: date-time}
        finished_at: {type: [string, 'null'], format: date-time}
        progress: {$ref: '#/components/schemas/Progress'}
        error_estimate: {$ref: '#/components/schemas/ErrorEstimate'}
        warnings: {type: array, items: {type: string}}
        error:
          type: [object, 'null']
          description: Why the job failed.
          additionalProperties: false
          required: [code, message]
          properties:
            code: {type: string}
            message: {type: string}
        frames: {type: integer, minimum: 0}
        attempts: {type: integer, minimum: 0, description: Runs started (more than 1 after a restart).}
        has_image: {type: boolean}
        reference:
          oneOf:
            - {$ref: '#/components/schemas/Reference'}
            - type: 'null'
        links:
          type: object
          additionalProperties: false
          required: [self, image_png, image_exr, frames, events, report, report_svg]
          properties:
            self: {type: string}
            image_png: {type: string}
            image_exr: {type: string}
            frames: {type: string}
            events: {type: string}
            report: {type: string}
            report_svg: {type: string}
    JobList:
      type: object
      additionalProperties: false
      required: [jobs, total, limit, offset, next_offset]
      properties:
        jobs: {type: array, items: {$ref: '#/components/schemas/Job'}}
        total: {type: integer, minimum: 0}
        limit: {type: integer, minimum: 1}
        offset: {type: integer, minimum: 0}
        next_offset: {type: [integer, 'null']}
    ProgressEvent:
      type: object
      additionalProperties: false
      required: [id, status, progress, error_estimate, frames]
      properties:
        id: {type: string, format: uuid}
        status: {$ref: '#/components/schemas/Status'}
        progress: {$ref: '#/components/schemas/Progress'}
        error_estimate: {$ref: '#/components/schemas/ErrorEstimate'}
        frames: {type: integer}
    FrameEvent:
      type: object
      additionalProperties: false
      required: [seq, spp, png, exr]
      properties:
        seq: {type: integer, minimum: 1}
        spp: {type: integer}
        png: {type: string}
        exr: {type: string}
    SceneList:
      type: object
      additionalProperties: false
      required: [scenes]
      properties:
        scenes:
          type: array
          items:
            type: object
            additionalProperties: false
            required: [name, resolution, shapes, lights, scene]
            properties:
              name: {type: string}
              resolution: {type: array, items: {type: integer}}
              shapes: {type: integer}
              lights: {type: integer}
              scene: {$ref: '#/components/schemas/Scene'}
    Asset:
      type: object
      additionalProperties: false
      required: [path, bytes]
      properties:
        path: {type: string, description: 'The path a scene names it by.'}
        bytes: {type: integer, minimum: 0}
    AssetList:
      type: object
      additionalProperties: false
      required: [assets]
      properties:
        assets:
          type: array
          items: {$ref: '#/components/schemas/Asset'}
    Health:
      type: object
      required: [status]
      properties:
        status: {type: string, enum: [ok, stopping, store_unwritable]}
        version: {type: string}
        error: {type: string, description: 'Why the store cannot be written (with store_unwritable).'}
    ShareRequest:
      type: object
      additionalProperties: false
      properties:
        ttl_s: {type: [integer, 'null'], minimum: 1, maximum: 604800, default: 3600, description: 'Seconds until the token expires (a whole number, also written 60.0); null: the default.'}
    JobShare:
      type: object
      additionalProperties: false
      required: [token, scope, expires_at, expires_in_s, urls]
      properties:
        token: {type: string, description: 'v1.{job id}.read.{expiry, Unix seconds}.{HMAC, hex}'}
        scope: {type: string, enum: [read]}
        expires_at: {type: string, format: date-time}
        expires_in_s: {type: integer, minimum: 1}
        urls:
          type: object
          additionalProperties: false
          required: [job, image_png, image_exr, frames, events, report, report_svg]
          properties:
            job: {type: string}
            image_png: {type: string}
            image_exr: {type: string}
            frames: {type: string}
            events: {type: string}
            report: {type: string}
            report_svg: {type: string}
    EventsShare:
      type: object
      additionalProperties: false
      required: [token, scope, expires_at, expires_in_s, url]
      properties:
        token: {type: string}
        scope: {type: string, enum: [read]}
        expires_at: {type: string, format: date-time}
        expires_in_s: {type: integer, minimum: 1}
        url: {type: string, description: /v1/events with the token.}
    Snapshot:
      type: object
      additionalProperties: false
      required: [jobs]
      properties:
        jobs: {type: array, items: {$ref: '#/components/schemas/Job'}}
