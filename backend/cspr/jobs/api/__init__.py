"""The job service's REST API as routes: :mod:`deps` (the dependencies, as ``Annotated`` aliases), :mod:`errors`
(the one error body and the OpenAPI ``responses`` of each route) and one module per resource (:mod:`jobs`,
:mod:`queue`, :mod:`robots`, :mod:`stream`, :mod:`health`, :mod:`console`). The handlers are thin: they check the
request, call the store, the scheduler or the bus, and shape the answer. :func:`cspr.jobs.app.create_app` puts them
together."""

#: Prefix of every REST route.
API = "/api/v1"
