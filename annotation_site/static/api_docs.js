// Starts Swagger UI on /api/docs (a file of its own: the site's CSP allows no inline script).
(function () {
  "use strict";
  var el = document.getElementById("swagger-ui");
  window.ui = SwaggerUIBundle({
    url: el.dataset.specUrl,
    dom_id: "#swagger-ui",
    deepLinking: true,
    validatorUrl: null,  // no badge fetched from another site
    presets: [SwaggerUIBundle.presets.apis],
    layout: "BaseLayout"
  });
})();
