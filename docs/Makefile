# The documentation site: `make -C docs html` (warnings are errors), then open _build/html/index.html.
SPHINXBUILD ?= python -m sphinx
BUILDDIR ?= _build

.PHONY: html clean
html:
	$(SPHINXBUILD) -W --keep-going -b html . $(BUILDDIR)/html

clean:
	rm -rf $(BUILDDIR) api/_generated
