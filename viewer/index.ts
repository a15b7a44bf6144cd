/**
 * Entry of the viewer bundle (dist/viewer/rti-viewer.js). Loading it defines <rti-viewer>.
 *
 * @example
 * <script type="module" src="viewer/rti-viewer.js"></script>
 * <rti-viewer src="datasets/coin/"></rti-viewer>
 */
import { defineRtiViewerElement } from './element.ts';

export { createViewer, RtiViewer, type RtiViewerApi, type ViewerOptions } from './viewer.ts';
export { RtiViewerElement, defineRtiViewerElement } from './element.ts';
export { RtiRenderer } from './renderer.ts';
export { loadModel, loadPlane, resolveDatasetUrl } from './loader.ts';
export { DatasetError, UnsupportedError } from './errors.ts';

defineRtiViewerElement();
