/* Greyscale decode of a rectangle of a JPEG, with libjpeg-turbo's partial decompression
 * (libjpeg-turbo 1.5 and later): jpeg_crop_scanline keeps the IDCT to the rectangle's columns
 * (widened to whole iMCUs), jpeg_skip_scanlines passes the rows above it without the IDCT, and
 * decoding stops after its last row. The pose sensor's tracker needs only the board's
 * neighbourhood; the rest of a 1280 x 720 frame is work for nothing.
 *
 * Errors longjmp back here (libjpeg's error_exit would exit the process) and come back as a
 * message; warnings (corrupt data that libjpeg can go on with) are ignored, as OpenCV does. */
#include <setjmp.h>
#include <stddef.h>
#include <stdio.h>
#include <string.h>

#include <jpeglib.h>

#ifndef LIBJPEG_TURBO_VERSION
#error "partial decompression needs libjpeg-turbo (jconfig.h defines LIBJPEG_TURBO_VERSION)"
#endif

struct cr_error {
    struct jpeg_error_mgr pub;
    jmp_buf jump;
    char *msg;
    size_t msg_cap;
};

static void cr_error_exit(j_common_ptr cinfo) {
    struct cr_error *e = (struct cr_error *)cinfo->err;
    char text[JMSG_LENGTH_MAX];
    (*cinfo->err->format_message)(cinfo, text);
    snprintf(e->msg, e->msg_cap, "%s", text);
    longjmp(e->jump, 1);
}

static void cr_emit_message(j_common_ptr cinfo, int level) {
    (void)cinfo;
    (void)level;
}

#define CR_INIT(cinfo, err, msg, msg_cap)                                              \
    do {                                                                                           \
        memset(&(cinfo), 0, sizeof(cinfo));                                                        \
        (cinfo).err = jpeg_std_error(&(err).pub);                                                  \
        (err).pub.error_exit = cr_error_exit;                                                      \
        (err).pub.emit_message = cr_emit_message;                                                  \
        (err).msg = (msg);                                                                         \
        (err).msg_cap = (msg_cap);                                                                 \
    } while (0)

/* The image's width and height from its header. 0, or -1 with `msg` set. */
int cr_jpeg_size(const unsigned char *buf, size_t len, int size[2], char *msg, size_t msg_cap) {
    struct jpeg_decompress_struct cinfo;
    struct cr_error err;
    CR_INIT(cinfo, err, msg, msg_cap);
    if (setjmp(err.jump)) {
        jpeg_destroy_decompress(&cinfo);
        return -1;
    }
    jpeg_create_decompress(&cinfo);
    jpeg_mem_src(&cinfo, buf, (unsigned long)len);
    jpeg_read_header(&cinfo, TRUE);
    size[0] = (int)cinfo.image_width;
    size[1] = (int)cinfo.image_height;
    jpeg_destroy_decompress(&cinfo);
    return 0;
}

/* Decode rows [rect[1], rect[3]) and at least columns [rect[0], rect[2]) of the JPEG `buf` as
 * grey: image row y, column x lands at out[(y - rect[1]) * stride + x], so `out` holds
 * (rect[3] - rect[1]) rows of `stride` >= width bytes; other bytes are left as they are. The
 * rectangle must lie inside the image (see cr_jpeg_size). On return `rect` holds the columns
 * decoded (widened to whole iMCUs, 8 or 16 px). 0 on success; -1 with `msg` set on a decoding
 * error; -2 when the rectangle or the stride does not fit the image. */
int cr_decode_gray_region(const unsigned char *buf, size_t len, unsigned char *out, size_t stride,
                          int rect[4], char *msg, size_t msg_cap) {
    struct jpeg_decompress_struct cinfo;
    struct cr_error err;
    CR_INIT(cinfo, err, msg, msg_cap);
    if (setjmp(err.jump)) {
        jpeg_destroy_decompress(&cinfo);
        return -1;
    }
    jpeg_create_decompress(&cinfo);
    jpeg_mem_src(&cinfo, buf, (unsigned long)len);
    jpeg_read_header(&cinfo, TRUE);
    if (rect[0] < 0 || rect[1] < 0 || rect[2] > (int)cinfo.image_width ||
        rect[3] > (int)cinfo.image_height || rect[2] <= rect[0] || rect[3] <= rect[1] ||
        stride < (size_t)cinfo.image_width) {
        jpeg_destroy_decompress(&cinfo);
        return -2;
    }
    cinfo.out_color_space = JCS_GRAYSCALE;
    jpeg_start_decompress(&cinfo);
    JDIMENSION x = (JDIMENSION)rect[0], w = (JDIMENSION)(rect[2] - rect[0]);
    if (w < cinfo.output_width) jpeg_crop_scanline(&cinfo, &x, &w);
    if (rect[1] > 0) jpeg_skip_scanlines(&cinfo, (JDIMENSION)rect[1]);
    while (cinfo.output_scanline < (JDIMENSION)rect[3]) {
        JSAMPROW row = out + (size_t)(cinfo.output_scanline - (JDIMENSION)rect[1]) * stride + x;
        jpeg_read_scanlines(&cinfo, &row, 1);
    }
    rect[0] = (int)x;
    rect[2] = (int)(x + w);
    jpeg_abort_decompress(&cinfo);
    jpeg_destroy_decompress(&cinfo);
    return 0;
}
