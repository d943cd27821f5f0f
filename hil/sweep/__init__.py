"""Design studies (``inpipe sweep``): study definition and loading (:mod:`.study`,
:mod:`.builtin`), cases and sampling (:mod:`.sampling`), one case on a worker
(:mod:`.case`), execution on Dask (:mod:`.execute`), the results store (:mod:`.store`),
the summary and plots (:mod:`.summary`) with their theory (:mod:`.theory`)."""
